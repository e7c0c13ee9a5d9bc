"""PyBullet world: the arm, the moving jaw phantom, at a 1 kHz control rate (``p.DIRECT``).

The arm loads from the same URDF as the Pinocchio model, fixed at the world origin, so the
simulation world **is** the robot ``base`` frame.  The jaw phantom is a separate body whose
pose is set kinematically every step from a :class:`navigation.sim.patient_motion.JawMotion`
(``T_base_jaw(t) = T_base_jaw0 · T_world_jaw(t)``, the motion's world being the jaw's rest
frame).  Neither body has collisions with the
other (the drill enters the bone; cutting forces are not modelled).

Three ways to drive the joints (``mode``):

- ``"servo"`` (default): a joint velocity interface like a real arm's (e.g. the Franka's):
  the commanded velocity is integrated into a position setpoint, which PyBullet's joint
  servos (``POSITION_CONTROL`` with the velocity as feed-forward, URDF efforts as maximum
  forces) track under gravity and the arm's inertia — ``stepSimulation`` at ``dt``;
- ``"velocity"``: PyBullet's raw joint velocity motors (``VELOCITY_CONTROL``): no position
  loop, the arm sags under gravity (≈ 1e-3 rad/s on the shoulder) and the controller's
  feedback must absorb it;
- ``"kinematic"``: ``q ← q + dq·dt`` written with ``resetJointState`` (exact tracking, no
  dynamics) — for tests that isolate the controller.

Joint compliance (:meth:`World.set_deflection`, :mod:`robot.sim.drilling_load`): under a load
the links sit ``δ`` [rad] beyond the motors — the servos hold the motor side at the setpoint,
the link side (what PyBullet's link frames show) is at ``setpoint + δ`` — and
:meth:`World.joint_state` reports the motor side, as a motor encoder reads it.

Poses are link *frames*: ``getLinkState(...)[4:6]`` (``[0:2]`` is the centre of mass!); the
base link's frame is recovered from its COM pose and the local inertial frame.  Units: m,
rad, s.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pybullet as p
from numpy.typing import ArrayLike

import urdf as urdf_pkg
from navigation.sim.patient_motion import JawMotion, StaticJaw
from planning.errors import InputError
from planning.se3 import Array, invert, make_transform
from robot.backend import JointState, RobotBackend
from robot.sim.layout import Layout, default_layout

_MOVABLE = (p.JOINT_REVOLUTE, p.JOINT_PRISMATIC)
#: Joint drive modes (see the module docstring).
MODES = ("servo", "velocity", "kinematic")
#: PyBullet position / velocity gains of the ``"servo"`` mode's joint servos.
SERVO_GAINS = (1.0, 1.0)
#: PyBullet constraint-solver iterations per step.
SOLVER_ITERATIONS = 20


def _pose(pos, quat) -> Array:
    R = np.array(p.getMatrixFromQuaternion(quat)).reshape(3, 3)
    return make_transform(R, pos)


def _pos_quat(T: Array) -> tuple[list[float], list[float]]:
    """Position and PyBullet quaternion (x, y, z, w) of a 4×4 transform (Shepperd's method,
    scalar arithmetic: scipy's Rotation costs ~50 µs per call, too much at 1 kHz)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = T[:3, :3].tolist()
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s]
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = [0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s]
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = [(m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = [(m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s]
    return T[:3, 3].tolist(), q


class World:
    """The simulated scene (see the module docstring).

    Parameters
    ----------
    layout: nominal jaw / camera poses and the ready configuration (default layout).
    jaw_motion: the patient motion (default: static).
    arm_urdf, jaw_urdf: URDF files (default: the shipped ones).
    mode: ``"servo"``, ``"velocity"`` or ``"kinematic"``.
    dt: simulation and control period [s] (1 ms).
    q0: initial joint configuration (default ``layout.q_ready``).
    """

    def __init__(
        self,
        layout: Layout | None = None,
        jaw_motion: JawMotion | None = None,
        *,
        arm_urdf: str | Path | None = None,
        jaw_urdf: str | Path | None = None,
        mode: str = "servo",
        dt: float = 1e-3,
        q0: ArrayLike | None = None,
        gravity: bool = True,
    ) -> None:
        if mode not in MODES:
            raise InputError(field="mode", value=mode, expected=" or ".join(map(repr, MODES)))
        if not (np.isfinite(dt) and 0 < dt <= 0.01):
            raise InputError(field="dt", value=dt, expected="in (0, 0.01] s")
        self.layout = layout or default_layout()
        if jaw_motion is not None and not isinstance(jaw_motion, JawMotion):
            raise InputError(
                field="jaw_motion", value=type(jaw_motion).__name__, expected="a JawMotion"
            )
        self.jaw_motion = jaw_motion or StaticJaw()
        self.mode = mode
        self.dt = float(dt)
        self.t = 0.0
        self.client = p.connect(p.DIRECT)
        c = self.client
        p.setTimeStep(self.dt, physicsClientId=c)
        # 20 constraint-solver iterations (default 50): the servos track to the same ~1e-5 rad
        # on this fixed-base arm, a step costs ~30 % less
        p.setPhysicsEngineParameter(numSolverIterations=SOLVER_ITERATIONS, physicsClientId=c)
        p.setGravity(0.0, 0.0, -9.81 if gravity else 0.0, physicsClientId=c)
        arm = Path(arm_urdf) if arm_urdf else urdf_pkg.path("dentnav_arm.urdf")
        jaw = Path(jaw_urdf) if jaw_urdf else urdf_pkg.path("jaw_phantom.urdf")
        self.robot = p.loadURDF(
            str(arm),
            basePosition=(0.0, 0.0, 0.0),
            useFixedBase=True,
            flags=p.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=c,
        )
        self.link_index: dict[str, int] = {
            p.getBodyInfo(self.robot, physicsClientId=c)[0].decode(): -1
        }
        names, indices, effort, vmax = [], [], [], []
        for i in range(p.getNumJoints(self.robot, physicsClientId=c)):
            info = p.getJointInfo(self.robot, i, physicsClientId=c)
            self.link_index[info[12].decode()] = i
            if info[2] in _MOVABLE:
                names.append(info[1].decode())
                indices.append(i)
                effort.append(info[10])
                vmax.append(info[11])
        self.joint_names: tuple[str, ...] = tuple(names)
        self.joint_indices = indices
        self.effort = np.array(effort)
        self.v_max = np.array(vmax)
        self._dq_cmd = np.zeros(len(indices))
        self._deflection = np.zeros(len(indices))
        self._deflected = False
        self._effort = self.effort.tolist()
        self._kp = [SERVO_GAINS[0]] * len(indices)
        self._kv = [SERVO_GAINS[1]] * len(indices)
        T_jaw0 = self.layout.T_base_jaw
        pos, quat = _pos_quat(T_jaw0)
        self.jaw = p.loadURDF(
            str(jaw),
            basePosition=pos,
            baseOrientation=quat,
            useFixedBase=True,
            physicsClientId=c,
        )
        self.jaw_link_index: dict[str, int] = {
            p.getBodyInfo(self.jaw, physicsClientId=c)[0].decode(): -1
        }
        for i in range(p.getNumJoints(self.jaw, physicsClientId=c)):
            self.jaw_link_index[p.getJointInfo(self.jaw, i, physicsClientId=c)[12].decode()] = i
        dyn = p.getDynamicsInfo(self.jaw, -1, physicsClientId=c)
        self._T_jawlink_inertial = _pose(dyn[3], dyn[4])
        self._jaw_t: float | None = None
        self._jaw_body_t: float | None = None
        self.reset_joints(self.layout.q_ready if q0 is None else q0)
        self._update_jaw()

    # --- joints ------------------------------------------------------------------------

    def reset_joints(self, q: ArrayLike, dq: ArrayLike | None = None) -> None:
        """Teleport the arm to ``q`` [rad] (velocities ``dq`` [rad/s], default 0)."""
        q = np.asarray(q, dtype=float)
        dq = np.zeros_like(q) if dq is None else np.asarray(dq, dtype=float)
        if q.shape != (len(self.joint_indices),) or not np.all(np.isfinite(q)):
            raise InputError(field="q", value=q, expected=f"{len(self.joint_indices)} values")
        for i, qi, vi in zip(self.joint_indices, q, dq):
            p.resetJointState(self.robot, i, float(qi), float(vi), physicsClientId=self.client)
        self._q_kin = q.copy()  # kinematic state / servo setpoint
        self._dq_cmd[:] = dq
        if self.mode != "kinematic":
            self._apply_motors()

    def joint_state(self) -> JointState:
        """Joint positions [rad] and velocities [rad/s] now."""
        if self.mode == "kinematic":
            return JointState(self.t, self._q_kin.copy(), self._dq_cmd.copy())
        states = p.getJointStates(self.robot, self.joint_indices, physicsClientId=self.client)
        q = np.array([s[0] for s in states])
        if self._deflected:
            q -= self._deflection  # the motor side (the encoder), not the link side
        return JointState(self.t, q, np.array([s[1] for s in states]))

    def set_deflection(self, delta: ArrayLike) -> None:
        """The joints' compliance deflection under the present load [rad] (link side minus
        motor side; module docstring).  Servo mode only (zero elsewhere is accepted).

        Raises:
            InputError: wrong shape, non-finite, or a deflection outside servo mode.
        """
        d = np.asarray(delta, dtype=float)
        if d.shape != self._deflection.shape or not np.all(np.isfinite(d)):
            raise InputError(field="deflection", value=d, expected=f"{len(d)} finite values")
        if self.mode != "servo" and np.any(d):
            raise InputError(field="deflection", value=self.mode, expected="servo mode")
        self._deflection[:] = d
        self._deflected = bool(np.any(d))

    def tip_jacobian(self) -> Array:
        """PyBullet's linear Jacobian (3×n) of the ``tip`` link origin at the link-side
        joints now (the simulation's own, not the controller's model)."""
        states = p.getJointStates(self.robot, self.joint_indices, physicsClientId=self.client)
        q = [s[0] for s in states]
        zero = [0.0] * len(q)
        lin, _ = p.calculateJacobian(
            self.robot, self.link_index["tip"], [0.0, 0.0, 0.0], q, zero, zero,
            physicsClientId=self.client,
        )  # fmt: skip
        return np.array(lin)

    def command_velocity(self, dq: ArrayLike) -> None:
        """Joint velocity command [rad/s] for the next steps (clipped to the URDF limits);
        a non-finite command is replaced by zero (hold)."""
        dq = np.asarray(dq, dtype=float)
        if dq.shape != self._dq_cmd.shape or not np.all(np.isfinite(dq)):
            dq = np.zeros_like(self._dq_cmd)
        np.clip(dq, -self.v_max, self.v_max, out=self._dq_cmd)

    def _apply_motors(self) -> None:
        if self.mode == "velocity":
            p.setJointMotorControlArray(
                self.robot,
                self.joint_indices,
                p.VELOCITY_CONTROL,
                targetVelocities=self._dq_cmd.tolist(),
                forces=self._effort,
                physicsClientId=self.client,
            )
        else:
            target = self._q_kin + self._deflection if self._deflected else self._q_kin
            p.setJointMotorControlArray(
                self.robot,
                self.joint_indices,
                p.POSITION_CONTROL,
                targetPositions=target.tolist(),
                targetVelocities=self._dq_cmd.tolist(),
                forces=self._effort,
                positionGains=self._kp,
                velocityGains=self._kv,
                physicsClientId=self.client,
            )

    # --- time --------------------------------------------------------------------------

    def step(self, n: int = 1) -> None:
        """Advance ``n`` periods: integrate/step the arm, move the jaw to ``T_base_jaw(t)``."""
        for _ in range(n):
            if self.mode == "kinematic":
                self._q_kin += self._dq_cmd * self.dt
                for i, qi in zip(self.joint_indices, self._q_kin.tolist()):
                    p.resetJointState(self.robot, i, qi, physicsClientId=self.client)
            else:
                if self.mode == "servo":
                    self._q_kin += self._dq_cmd * self.dt
                self._apply_motors()
                p.stepSimulation(physicsClientId=self.client)
            self.t += self.dt
            self._update_jaw()

    def _update_jaw(self) -> None:
        """Mark the jaw's pose out of date; it is computed on demand (:attr:`T_base_jaw`) and
        the PyBullet body is moved before any query of its links (:meth:`jaw_pose`) — the
        jaw has no collision with the arm, so nothing in the physics step depends on it."""
        self._jaw_t = None

    @property
    def T_base_jaw(self) -> Array:
        """TRUE pose of the jaw in ``base`` now (4×4; a new array whenever it changes)."""
        if self._jaw_t != self.t:
            self._T_base_jaw = self.layout.T_base_jaw @ self.jaw_motion.T_world_jaw(self.t)
            self._jaw_t = self.t
        return self._T_base_jaw

    def _sync_jaw_body(self) -> None:
        if self._jaw_body_t != self.t:
            pos, quat = _pos_quat(self.T_base_jaw @ self._T_jawlink_inertial)
            p.resetBasePositionAndOrientation(self.jaw, pos, quat, physicsClientId=self.client)
            self._jaw_body_t = self.t

    # --- true poses (ground truth) -----------------------------------------------------

    def link_pose(self, name: str) -> Array:
        """True ``T_base_<link>`` of an arm link (``flange``, ``tool``, ``tip``, ``link3``...)."""
        i = self._index(self.link_index, name, "arm link")
        if i < 0:
            return np.eye(4)  # the base link is the world frame
        ls = p.getLinkState(
            self.robot, i, computeForwardKinematics=True, physicsClientId=self.client
        )
        return _pose(ls[4], ls[5])

    def link_com(self, name: str) -> Array:
        """Position [m] of an arm link's centre of mass (``getLinkState(...)[0]``)."""
        i = self._index(self.link_index, name, "arm link")
        if i < 0:
            return np.asarray(p.getBasePositionAndOrientation(self.robot)[0])
        ls = p.getLinkState(
            self.robot, i, computeForwardKinematics=True, physicsClientId=self.client
        )
        return np.asarray(ls[0])

    def jaw_pose(self, name: str = "jaw") -> Array:
        """True ``T_base_<link>`` of a jaw-phantom link (``jaw``, ``bone``, ``patient``)."""
        i = self._index(self.jaw_link_index, name, "jaw link")
        self._sync_jaw_body()
        if i < 0:
            pos, quat = p.getBasePositionAndOrientation(self.jaw, physicsClientId=self.client)
            return _pose(pos, quat) @ invert(self._T_jawlink_inertial)
        ls = p.getLinkState(self.jaw, i, computeForwardKinematics=True, physicsClientId=self.client)
        return _pose(ls[4], ls[5])

    @staticmethod
    def _index(table: dict[str, int], name: str, what: str) -> int:
        if name not in table:
            raise InputError(field=what, value=name, expected="one of " + ", ".join(table))
        return table[name]

    # --- lifetime ----------------------------------------------------------------------

    def close(self) -> None:
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = None

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass


class PyBulletBackend(RobotBackend):
    """:class:`RobotBackend` over a :class:`World` (one ``step`` = one control period)."""

    def __init__(self, world: World) -> None:
        self.world = world
        self.dt = world.dt
        self.joint_names = world.joint_names

    def read_joints(self) -> JointState:
        return self.world.joint_state()

    def command_velocity(self, dq: Array) -> None:
        self.world.command_velocity(dq)

    def step(self) -> None:
        self.world.step()
