"""The simulation's TRUE planned axis as an axis source: always fresh (controller tests).

``T_base_jaw(t) · T_jaw_path`` read from the PyBullet world, with (``feedforward``) its true
velocity.  Simulation only: an estimator never sees it (product code takes the tracker,
:class:`robot.tracked_axis.TrackedAxis`).  Units: m, rad, s.
"""

from __future__ import annotations

import math

import numpy as np

from planning.se3 import Array
from robot.axis_source import AxisEstimate, AxisSource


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


__all__ = ["GroundTruthAxis"]
