"""Where the drilling loop's planned axis comes from: :class:`AxisSource` and its estimate.

:class:`AxisEstimate` is what a source knows at one tick (the axis in ``base``, the markers'
ages, the patient's velocity, the monitors' verdict, whether a frame was missed and how many
consistent frames the estimate rests on); :class:`GroundTruthAxis` is the simulation's TRUE
axis, always fresh (controller tests).  The tracker in the loop is
:class:`robot.tracked_axis.TrackedAxis`.  Re-exported by :mod:`robot.loop`.  Units: m, rad, s.
"""

from __future__ import annotations

import abc
import math
from typing import NamedTuple

import numpy as np

from planning.se3 import Array

#: ``AxisEstimate.settled_frames`` of a source that is always settled.
SETTLED = 1 << 30


class AxisEstimate(NamedTuple):
    """What the axis source knows at time ``t``.

    T_base_path: planned axis in ``base`` (4×4); tool_age / patient_age: age [s] of the latest
    usable pose of each marker; depth_estimate: tracked tip depth [m] for the depth stop
    (``None``: forward kinematics); velocity [m/s] / angular_velocity [rad/s]: motion of the
    path frame in ``base`` (feed-forward), or ``None``; moving: the patient is moving
    abruptly (a jerk): the loop pauses the feed until it settles.  monitors_ok: no
    independent monitor (:mod:`robot.monitors`) flags a fault; monitor_text: the failing
    one's verdict.  While a monitor fails the loop treats tracking as untrusted: the axis
    stays frozen in ``base`` and the supervisor holds.  overdue: the latest camera frame
    lacked a usable pose of a marker, or the next frame is late (the pose will be stale
    soon): the loop pauses the feed at once, a frame before the stale hold.  settled_frames:
    consecutive frames, both markers seen, over which the axis stayed consistent (frame to
    frame within the source's tolerances; :data:`SETTLED` for a source that is always
    settled): after tracking was untrusted the loop trusts it again only once this reaches
    its ``settle_frames``.
    """

    T_base_path: Array
    tool_age: float
    patient_age: float
    depth_estimate: float | None = None
    velocity: Array | None = None
    angular_velocity: Array | None = None
    moving: bool = False
    monitors_ok: bool = True
    monitor_text: str | None = None
    overdue: bool = False
    settled_frames: int = SETTLED


class AxisSource(abc.ABC):
    """Where the controller's planned axis comes from."""

    @abc.abstractmethod
    def estimate(self, t: float, q: Array) -> AxisEstimate:
        """The axis at time ``t`` [s] with the arm at ``q`` [rad]."""


class GroundTruthAxis(AxisSource):
    """The TRUE axis from the simulation: ``T_base_jaw(t) · T_jaw_path``, always fresh; with
    ``feedforward`` also its true velocity (central difference of the jaw motion over 1 ms,
    refreshed every 10 ms)."""

    def __init__(self, world, T_jaw_path: Array, feedforward: bool = True) -> None:
        self.world = world
        self.T_jaw_path = np.asarray(T_jaw_path, dtype=float)
        self.feedforward = feedforward
        self._t_ff = -math.inf
        self._vw: tuple[Array | None, Array | None] = (None, None)

    def estimate(self, t: float, q: Array) -> AxisEstimate:
        T = self.world.T_base_jaw @ self.T_jaw_path
        if not self.feedforward:
            return AxisEstimate(T, 0.0, 0.0)
        if t - self._t_ff < 0.01:  # the patient's velocity changes slowly: refresh at 100 Hz
            return AxisEstimate(T, 0.0, 0.0, None, *self._vw)
        self._t_ff = t
        h = 5e-4
        motion, T0 = self.world.jaw_motion, self.world.layout.T_base_jaw
        Ta = T0 @ motion.T_world_jaw(t - h) @ self.T_jaw_path
        Tb = T0 @ motion.T_world_jaw(t + h) @ self.T_jaw_path
        v = (Tb[:3, 3] - Ta[:3, 3]) / (2 * h)
        w = _log3(Tb[:3, :3] @ Ta[:3, :3].T) / (2 * h)
        self._vw = (v, w)
        return AxisEstimate(T, 0.0, 0.0, None, v, w)


def _log3(R: Array) -> Array:
    """Rotation vector of a (near-identity) rotation matrix [rad]."""
    c = max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0))
    th = math.acos(c)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return 0.5 * w if th < 1e-9 else w * (th / (2.0 * math.sin(th)))


__all__ = ["SETTLED", "AxisEstimate", "AxisSource", "GroundTruthAxis"]
