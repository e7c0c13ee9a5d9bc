"""The arm's kinematic model: one Pinocchio model/data pair, updated once per control tick.

:class:`RobotModel` loads a URDF with an :class:`~robot.arm_config.ArmConfig` (frame names,
the limits the URDF lacks, locked joints; default: the shipped arm's) after checking them
(:func:`describe_arm`): the frames must exist, and every joint of the arm chain
``base → tip`` must have position, velocity and acceleration limits from the URDF or the
config, otherwise a :class:`~planning.errors.RobotModelError` (a malformed URDF) or an
:class:`~planning.errors.InputError` (a limit given nowhere) names the frame or joint *before*
anything moves.  Joints off the chain (a gripper's fingers) are locked out of the model.

Per tick, :meth:`RobotModel.update` runs **one** kinematic pass —
``pin.computeJointJacobians`` (which includes the forward kinematics) and
``pin.updateFramePlacements`` — and caches the drill tip's pose and its
``LOCAL_WORLD_ALIGNED`` Jacobian, which is all the path tasks and the depth stop read.
Other frames are available on demand (:meth:`placement`, :meth:`jacobian`) from the same pass.

Ownership (pink's ``Configuration``): a model's per-tick state has **one owner** — the loop
that calls :meth:`update` once per tick (:class:`robot.loop.DrillLoop`, or an offline check on
its own :meth:`fork`).  Tasks, limits and the controller receive the model explicitly and only
read it: ``q``, ``J_tip`` (and its row views) and ``limit_distance`` are read-only views of
buffers only :meth:`update` writes, and ``p_tip`` / ``R_tip`` are read-only too.  Each update
gets a new, process-wide unique :attr:`version`, which is what per-tick caches key on
(:meth:`robot.target.PathTarget.tip_offsets`).

Frames: the model's world is the robot ``base`` frame; poses are ``T_base_<frame>`` (4×4, m).
Jacobians map joint velocities [rad/s] to the frame origin's linear velocity [m/s] (rows 0–2)
and the angular velocity [rad/s] (rows 3–5), both expressed along the base axes.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

import urdf as urdf_pkg
from planning.errors import RobotModelError, ShapeError
from planning.se3 import Array
from robot.arm_config import DEFAULT_ARM, ArmConfig
from robot.urdf_arm import EXPECTED_FRAMES as EXPECTED_FRAMES
from robot.urdf_arm import ArmDescription, build_chain_model, describe_arm
from robot.urdf_arm import validate_urdf as validate_urdf

#: The shipped arm.
DEFAULT_URDF: Path = urdf_pkg.path("dentnav_arm.urdf")

#: Joint acceleration limits [rad/s²] of the shipped (Panda-parameter) arm, by joint name:
#: :data:`robot.arm_config.DEFAULT_ARM`'s (kept here for existing readers).
DEFAULT_ACCELERATION_LIMITS: dict[str, float] = {
    n: float(lim.acceleration) for n, lim in DEFAULT_ARM.joints.items() if lim.acceleration
}

#: Versions of the kinematic states of all models (unique in the process).
_VERSIONS = itertools.count(1)


def _readonly(a: Array) -> Array:
    """A non-writeable view of ``a``."""
    v = a.view()
    v.flags.writeable = False
    return v


class RobotModel:
    """Pinocchio model + data of the arm, and the per-tick kinematic state.

    Parameters
    ----------
    urdf_path:
        The arm URDF (default: the config's ``urdf``, else the shipped ``dentnav_arm.urdf``).
    config:
        Frame names, limits the URDF lacks and locked joints (:mod:`robot.arm_config`;
        default :data:`~robot.arm_config.DEFAULT_ARM`, the shipped arm's).
    frames:
        Frames that must exist (default: the config's ``required_frames``).
    tip_frame:
        The frame whose pose and Jacobian are cached every tick (default: the config's tip).
    acceleration_limit:
        Joint acceleration limits [rad/s²] overriding the config's and the URDF's: a scalar,
        an array of ``nv`` or ``None``.

    Only the arm chain (the moving joints ``base → tip``) is in the model: every other
    joint (a gripper's fingers, another branch) is locked at its configured position
    (``pin.buildReducedModel``), so the QP, the joint margins and the singularity guard never
    see it.  When ``base`` is not the URDF's root the model is re-rooted there: poses and
    Jacobians are in ``base``.

    Attributes (valid after :meth:`update`; all read-only)
    ----------
    q: the configuration [rad] of the last update (a view: copy it to keep it).
    version: unique number of the last update's kinematic state.
    T_base_tip: pose of the tip frame in ``base`` (4×4 copy).
    p_tip: tip position [m] in ``base`` (3,);  R_tip: tip orientation (3×3) (views of the
        model's data, rewritten by each update: copy them to keep them across ticks).
    J_tip: tip Jacobian (6×nv), ``LOCAL_WORLD_ALIGNED``; ``J_lin = J_tip[:3]``, ``J_ang = J_tip[3:]``.
    limit_distance: ``[q_max − q; q − q_min]`` (2×nv) [rad], negative outside a limit.
    """

    def __init__(
        self,
        urdf_path: str | Path | None = None,
        *,
        config: ArmConfig | None = None,
        frames: Sequence[str] | None = None,
        tip_frame: str | None = None,
        acceleration_limit: float | ArrayLike | None = None,
    ) -> None:
        config = DEFAULT_ARM if config is None else config
        if tip_frame is not None and tip_frame != config.tip:
            config = dataclasses.replace(config, tip=tip_frame)
        self.config: ArmConfig = config
        path = urdf_path if urdf_path is not None else config.urdf
        self.urdf_path = Path(path) if path is not None else DEFAULT_URDF
        frames = config.required_frames if frames is None else tuple(frames)
        frames = tuple(dict.fromkeys((*frames, config.flange, config.tip)))
        arm = describe_arm(
            self.urdf_path, config, frames, need_acceleration=acceleration_limit is None
        )
        self.description: ArmDescription = arm
        self.model: pin.Model = build_chain_model(arm, config.base)
        self.data: pin.Data
        self.nq: int = int(self.model.nq)
        self.nv: int = int(self.model.nv)
        if self.nq != self.nv or self.nv != len(arm.chain):
            raise RobotModelError(
                field="joints",
                value=f"nq={self.nq}, nv={self.nv}",
                expected=f"{len(arm.chain)} one-DOF joints (revolute or prismatic)",
            )
        self.joint_names: tuple[str, ...] = tuple(self.model.names[1:])
        lim = [arm.limits[n] for n in self.joint_names]
        self.q_min: Array = np.array([x["lower"] for x in lim])
        self.q_max: Array = np.array([x["upper"] for x in lim])
        self.v_max: Array = np.array([x["velocity"] for x in lim])
        self.tau_max: Array = np.array([x["effort"] for x in lim])
        self.model.lowerPositionLimit[:] = self.q_min
        self.model.upperPositionLimit[:] = self.q_max
        self.model.velocityLimit[:] = self.v_max
        if acceleration_limit is None:
            self.a_max: Array = np.array([x["acceleration"] for x in lim])
        else:
            self.a_max = self._acceleration_limits(acceleration_limit)
        self.base_frame, self.flange_frame = config.base, config.flange
        self._frame_ids = {name: self.frame_id(name) for name in frames}
        self.tip_frame = config.tip
        self._tip_id = self._frame_ids[config.tip]
        self._lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        self._init_state()
        self.update(self.neutral())

    @property
    def locked_joints(self) -> dict[str, float]:
        """The joints off the arm chain and the positions they are locked at."""
        return dict(self.description.locked)

    def _init_state(self) -> None:
        """The per-tick buffers (only :meth:`update` writes them) and their read-only views."""
        self.data = self.model.createData()
        self._q = self.neutral()
        self._J = np.zeros((6, self.nv))
        # distances to the position limits, [q_max − q; q − q_min] (2, nv), for the limits
        self._D = np.zeros((2, self.nv))
        self.q: Array = _readonly(self._q)
        self.J_tip: Array = _readonly(self._J)
        self.J_lin: Array = self.J_tip[:3]
        self.J_ang: Array = self.J_tip[3:]
        self.limit_distance: Array = _readonly(self._D)
        # read-only views of the tip placement inside ``data`` (rewritten by every update)
        oMtip = self.data.oMf[self._tip_id]
        self.p_tip: Array = _readonly(oMtip.translation)
        self.R_tip: Array = _readonly(oMtip.rotation)
        self._Q2 = np.vstack([self.q_max, -self.q_min])
        self._S = np.array([[1.0], [-1.0]])
        self.ticks = 0
        self.version = 0

    def fork(self) -> RobotModel:
        """A model of the same arm with its own per-tick state (its own Pinocchio data),
        updated at this model's ``q``: for offline checks that must not touch the state of
        the loop's model (:func:`robot.reach.check_reachable`).  The Pinocchio model and the
        limits are shared (never written)."""
        twin = object.__new__(RobotModel)
        twin.__dict__.update({k: v for k, v in self.__dict__.items() if k not in _STATE})
        twin._frame_ids = dict(self._frame_ids)
        twin._init_state()
        twin.update(self.q)
        return twin

    # --- construction helpers ------------------------------------------------------------

    def _acceleration_limits(self, value: float | ArrayLike) -> Array:
        arr = np.asarray(value, dtype=float)
        arr = np.full(self.nv, float(arr)) if arr.ndim == 0 else arr
        if arr.shape != (self.nv,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            raise RobotModelError(
                field="acceleration_limit",
                value=arr,
                expected=f"a positive scalar or {self.nv} positive values [rad/s²]",
            )
        return arr

    def frame_id(self, name: str) -> int:
        """Pinocchio frame index of ``name``; :class:`RobotModelError` if it does not exist."""
        if not self.model.existFrame(name):
            raise RobotModelError(
                field=f"frame '{name}'", value="missing", expected="a frame of the URDF"
            )
        return int(self.model.getFrameId(name))

    # --- configurations ------------------------------------------------------------------

    def neutral(self) -> Array:
        """Mid-range configuration [rad] (inside every joint limit)."""
        return 0.5 * (self.q_min + self.q_max)

    def random_configuration(self, rng: np.random.Generator, margin: float = 0.05) -> Array:
        """Uniform random configuration inside the limits, ``margin`` [rad] from each."""
        return rng.uniform(self.q_min + margin, self.q_max - margin)

    def check_configuration(self, q: ArrayLike, name: str = "q") -> Array:
        """``q`` as a float array of shape (nq,) (finite), else :class:`ShapeError`."""
        arr = np.asarray(q, dtype=float)
        if arr.shape != (self.nq,) or not np.all(np.isfinite(arr)):
            raise ShapeError(field=name, value=arr, expected=f"{self.nq} finite joint values")
        return arr

    def limit_violations(self, q: ArrayLike, tol: float = 0.0) -> list[str]:
        """Names of the joints of ``q`` outside their position limits (by more than ``tol``)."""
        q = np.asarray(q, dtype=float)
        bad = (q < self.q_min - tol) | (q > self.q_max + tol)
        return [self.joint_names[i] for i in np.flatnonzero(bad)]

    # --- per-tick update -----------------------------------------------------------------

    def update(self, q: Array) -> None:
        """One kinematic pass at ``q`` [rad] (shape (nq,)): joint Jacobians + FK, frame
        placements, and the cached tip pose / Jacobian.  Call once per control tick."""
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        self._J[:] = pin.getFrameJacobian(model, data, self._tip_id, self._lwa)
        self._q[:] = q
        D = self._D
        np.multiply(self._S, q, out=D)
        np.subtract(self._Q2, D, out=D)
        self.ticks += 1
        self.version = next(_VERSIONS)

    @property
    def T_base_tip(self) -> Array:
        """Pose of the tip in ``base`` (4×4 copy) at the last :meth:`update`."""
        return np.array(self.data.oMf[self._tip_id].homogeneous)

    def placement(self, name: str) -> Array:
        """``T_base_<name>`` (4×4 copy) from the last :meth:`update`."""
        fid = self._frame_ids.get(name)
        if fid is None:
            fid = self._frame_ids[name] = self.frame_id(name)
        return np.array(self.data.oMf[fid].homogeneous)

    def jacobian(self, name: str) -> Array:
        """Frame Jacobian (6×nv, ``LOCAL_WORLD_ALIGNED``) of ``name`` at the last update."""
        fid = self._frame_ids.get(name)
        if fid is None:
            fid = self._frame_ids[name] = self.frame_id(name)
        return np.array(pin.getFrameJacobian(self.model, self.data, fid, self._lwa))

    def forward(self, q: ArrayLike, name: str | None = None) -> Array:
        """``T_base_<name>`` at ``q`` without touching the per-tick state (uses its own data)."""
        q = self.check_configuration(q)
        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, q)
        name = self.tip_frame if name is None else name
        fid = self._frame_ids.get(name)
        fid = self.frame_id(name) if fid is None else fid
        return np.array(data.oMf[fid].homogeneous)

    def set_tip(self, T_flange_tip: ArrayLike) -> None:
        """Place the tip frame at ``T_flange_tip`` (4×4, m) on the flange: a calibrated drill
        tip in place of the URDF's (:mod:`robot.sim.tip_calibration`).  The Pinocchio model
        is changed in place, so its forks see it too; the next :meth:`update` uses it.

        Raises:
            TransformError: ``T_flange_tip`` is not a rigid transform.
        """
        from planning.se3 import validate_transform

        T = validate_transform(np.asarray(T_flange_tip, dtype=float), "T_flange_tip")
        flange = self.model.frames[self.frame_id(self.flange_frame)]
        tip = self.model.frames[self._tip_id]
        if tip.parentJoint != flange.parentJoint:
            raise RobotModelError(
                field="tip frame", value=f"on joint {tip.parentJoint}",
                expected=f"on the flange's joint {flange.parentJoint}",
            )  # fmt: skip
        self.model.frames[self._tip_id].placement = flange.placement * pin.SE3(T)
        self.update(np.array(self.q))

    def integrate(self, q: Array, dq: Array, dt: float) -> Array:
        """``q ⊕ dq·dt`` on the configuration manifold (``pin.integrate``)."""
        return pin.integrate(self.model, q, dq * dt)

    def __repr__(self) -> str:
        return f"RobotModel({self.urdf_path.name}, nv={self.nv}, tip={self.tip_frame!r})"


#: Attributes of the per-tick state (not shared by :meth:`RobotModel.fork`).
_STATE = frozenset(
    {"data", "_q", "_J", "_D", "q", "J_tip", "J_lin", "J_ang", "limit_distance", "p_tip",
     "R_tip", "_Q2", "_S", "ticks", "version"}
)  # fmt: skip
