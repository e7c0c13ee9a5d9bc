"""The planned drilling axis as the controller sees it, refreshed every tick.

A :class:`PathTarget` holds ``T_base_path`` — the ``path`` frame of DESIGN.md (origin at the
planned entry point, z along the implant axis toward the apex) expressed in the robot ``base``
frame — plus the feed reference along that axis and, optionally, the *estimated* tip depth
used by the hard depth stop.  One instance is shared by the path tasks (lateral, axis
alignment, depth) and the depth-stop limit, so the closed loop sets it once per tick::

    target.set(T_base_path, depth_ref=d_ref, depth_rate=v_ref, depth_estimate=d_est)

Every :meth:`PathTarget.set` bumps :attr:`PathTarget.version`; the tip's offsets in the path
frame, which the path tasks and the depth stop all read in one tick, are computed once per
(model state, target) version pair by :meth:`PathTarget.tip_offsets` — an explicit key, not the
identity of an array.

Where ``T_base_path`` comes from is the caller's business: ground truth in the simulation
tests of this round; in the closed loop, the tracked chain (paper eq. 1) mapped into ``base``
by the hand-eye calibration (``T_base_cam · T_cam_patient · T_patient_path``).

Units: metres, metres per second.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from planning.errors import InputError
from planning.se3 import Array, as_array, validate_transform
from robot.model import RobotModel


class PathTarget:
    """Planned axis in ``base`` + feed reference (see the module docstring).

    Attributes
    ----------
    T_base_path: 4×4 pose of the path frame in ``base``.
    origin: planned entry point in ``base`` [m] (view of ``T_base_path[:3, 3]``).
    x, y, z: path axes in ``base`` (views); ``z`` points along the drilling direction.
    P_lat: 2×3 matrix ``[xᵀ; yᵀ]`` (lateral projection), contiguous.
    o_f, x_f, y_f, z_f: the same vectors as tuples of floats.
    depth_ref: depth reference along ``z`` [m] (negative = above the entry point).
    depth_rate: time derivative of ``depth_ref`` [m/s] (feed-forward).
    depth_estimate: the estimated tip depth [m] for the depth stop, or ``None`` to use the
        depth from the robot's forward kinematics against this axis.
    v_f, w_f: linear [m/s] and angular [rad/s] velocity of the path frame in ``base`` (the
        patient's motion; feed-forward of the path tasks), floats, default zero.
    version: incremented by every :meth:`set`.
    """

    def __init__(
        self,
        T_base_path: ArrayLike | None = None,
        depth_ref: float = 0.0,
        depth_rate: float = 0.0,
        depth_estimate: float | None = None,
    ) -> None:
        self.T_base_path: Array = np.eye(4)
        self.origin: Array = self.T_base_path[:3, 3]
        self.x: Array = self.T_base_path[:3, 0]
        self.y: Array = self.T_base_path[:3, 1]
        self.z: Array = self.T_base_path[:3, 2]
        self.P_lat: Array = np.zeros((2, 3))
        self.depth_ref = 0.0
        self.depth_rate = 0.0
        self.depth_estimate: float | None = None
        self.version = 0
        self._off_key = (-1, -1)  # (model version, target version) of _off_val
        self._off_val = (0.0, 0.0, 0.0)
        self.v_f = (0.0, 0.0, 0.0)
        self.w_f = (0.0, 0.0, 0.0)
        self.set(
            np.eye(4) if T_base_path is None else T_base_path,
            depth_ref=depth_ref,
            depth_rate=depth_rate,
            depth_estimate=depth_estimate,
        )

    def set(
        self,
        T_base_path: ArrayLike | None = None,
        *,
        depth_ref: float | None = None,
        depth_rate: float | None = None,
        depth_estimate: float | None = None,
        velocity: ArrayLike | None = None,
        angular_velocity: ArrayLike | None = None,
        validate: bool = True,
    ) -> None:
        """Update the axis (when given) and the references.  ``depth_estimate`` is replaced
        on every call (``None`` = use forward kinematics).  ``velocity`` [m/s] and
        ``angular_velocity`` [rad/s] (both in ``base``, of the path frame — i.e. the patient's
        motion) are feed-forward terms, kept until given again.  ``validate=False`` skips the
        rigid-transform check in the hot loop when the caller already guarantees it."""
        self.version += 1
        if velocity is not None:
            self.v_f = _vec3(velocity, "velocity")
        if angular_velocity is not None:
            self.w_f = _vec3(angular_velocity, "angular_velocity")
        if T_base_path is not None:
            T = validate_transform(T_base_path, "T_base_path") if validate else T_base_path
            self.T_base_path[:] = T
            self.P_lat[0] = self.x
            self.P_lat[1] = self.y
            # plain-float copies for the tasks' scalar arithmetic (numpy is slow on 3-vectors)
            self.o_f = tuple(self.origin.tolist())
            self.x_f = tuple(self.x.tolist())
            self.y_f = tuple(self.y.tolist())
            self.z_f = tuple(self.z.tolist())
        if depth_ref is not None:
            self.depth_ref = _finite(depth_ref, "depth_ref")
        if depth_rate is not None:
            self.depth_rate = _finite(depth_rate, "depth_rate")
        self.depth_estimate = (
            None if depth_estimate is None else _finite(depth_estimate, "depth_estimate")
        )

    def tip_offsets(self, model: RobotModel) -> tuple[float, float, float]:
        """:meth:`offsets` of the model's tip, computed once per ``(model.version,
        self.version)``: the tasks and the depth stop of one tick share one evaluation."""
        key = (model.version, self.version)
        if key != self._off_key:
            self._off_val = self.offsets(model.p_tip)
            self._off_key = key
        return self._off_val

    def offsets(self, p_base_tip: Array) -> tuple[float, float, float]:
        """``(x, y, z)`` of a tip position in the path frame, in plain floats (hot path)."""
        px, py, pz = p_base_tip.tolist()
        ox, oy, oz = self.o_f
        dx, dy, dz = px - ox, py - oy, pz - oz
        x, y, z = self.x_f, self.y_f, self.z_f
        return (
            x[0] * dx + x[1] * dy + x[2] * dz,
            y[0] * dx + y[1] * dy + y[2] * dz,
            z[0] * dx + z[1] * dy + z[2] * dz,
        )

    def point_velocity(self, p_base_tip: Array) -> tuple[float, float, float]:
        """Velocity [m/s] (in ``base``) of the path-frame point at the tip position:
        ``v + ω × (p − o)`` — how fast the planned axis moves under the tip."""
        px, py, pz = p_base_tip.tolist()
        ox, oy, oz = self.o_f
        dx, dy, dz = px - ox, py - oy, pz - oz
        vx, vy, vz = self.v_f
        wx, wy, wz = self.w_f
        return vx + wy * dz - wz * dy, vy + wz * dx - wx * dz, vz + wx * dy - wy * dx

    def deviations(self, p_base_tip: Array, z_base_tip: Array) -> tuple[float, float, float]:
        """Guidance figures of a tip against this axis (DESIGN.md): ``(lateral [m], angle
        [rad], depth [m])`` — lateral = √(x²+y²) and depth = z of the tip in ``path``, angle
        between the drill axis ``z_base_tip`` (unit) and the planned axis.  Plain floats."""
        x, y, d = self.offsets(p_base_tip)
        a, b, c = z_base_tip.tolist()
        zx, zy, zz = self.z_f
        cx, cy, cz = ay_bz(zy, zz, b, c), ay_bz(zz, zx, c, a), ay_bz(zx, zy, a, b)
        angle = math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), zx * a + zy * b + zz * c)
        return math.hypot(x, y), angle, d

    def tip_in_path(self, p_base_tip: ArrayLike) -> Array:
        """Tip position in the path frame ``(x, y, z)`` [m]: lateral = √(x²+y²), depth = z."""
        d = np.asarray(p_base_tip, dtype=float) - self.origin
        return self.T_base_path[:3, :3].T @ d

    def depth_of(self, p_base_tip: ArrayLike) -> float:
        """Depth [m] of a tip position along the axis (``z`` in the path frame)."""
        return float(self.z @ (np.asarray(p_base_tip, dtype=float) - self.origin))


def ay_bz(ay: float, az: float, by: float, bz: float) -> float:
    """One component of a cross product: ``ay·bz − az·by``."""
    return ay * bz - az * by


def _vec3(value: ArrayLike, name: str) -> tuple[float, float, float]:
    """A finite 3-vector as a tuple of floats (tuples of 3 floats pass through: hot path)."""
    if type(value) is tuple and len(value) == 3:
        x, y, z = value
        if math.isfinite(x + y + z):
            return value  # type: ignore[return-value]
    return tuple(as_array(value, (3,), name).tolist())  # type: ignore[return-value]


def _finite(value: float, name: str) -> float:
    v = float(value)
    if not np.isfinite(v):
        raise InputError(field=name, value=value, expected="a finite number [m or m/s]")
    return v
