"""Seeded simulated pivoting sessions for tests, examples and benchmarks (paper eq. 3).

:class:`PivotSimulation` tilts a marker about a fixed divot, perturbs its LEDs and re-fits
the pose by SVD; :mod:`navigation.calibration.pivot` re-exports both names here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from navigation.markers.rigid import rigid_fit
from planning import se3
from planning.se3 import Array

#: A 5-LED planar T (20 mm grid) in its marker frame [m], for simulations.
T_PATTERN = np.array([[-0.02, 0, 0], [0, 0, 0], [0.02, 0, 0], [0, -0.02, 0], [0, -0.04, 0]])


@dataclass(frozen=True)
class PivotSimulation:
    """A seeded pivoting session: the marker tilted within ``max_tilt`` [rad] about a divot.

    LED positions are perturbed by Gaussian noise with per-axis std ``led_noise`` [m] in
    ``cam`` (default 0.06 mm lateral, 0.26 mm depth: 0.1 px centroid noise at 0.5 m with a
    120 mm baseline) and the pose re-fitted with :func:`navigation.markers.rigid.rigid_fit`.
    """

    tip_offset: Array = field(default_factory=lambda: np.array([0.005, -0.11, -0.015]))
    pivot_point: Array = field(default_factory=lambda: np.array([0.02, 0.01, 0.5]))
    max_tilt: float = math.radians(30.0)
    led_noise: tuple[float, float, float] = (0.06e-3, 0.06e-3, 0.26e-3)
    leds: Array = field(default_factory=lambda: T_PATTERN.copy())

    def poses(self, n: int, rng: np.random.Generator) -> Array:
        """``n`` noisy tracked poses ``T_cam_marker`` (n, 4, 4) [m]."""
        # neutral: marker facing the camera (marker z toward −cam z), tool pointing down
        R0 = np.diag([1.0, -1.0, -1.0])
        axes = rng.normal(size=(n, 3))
        axes /= np.linalg.norm(axes, axis=1, keepdims=True)
        angles = self.max_tilt * np.sqrt(rng.uniform(0, 1, n))
        out = np.empty((n, 4, 4))
        for k in range(n):
            R = se3.from_rotvec(axes[k] * angles[k])[:3, :3] @ R0
            t = self.pivot_point - R @ self.tip_offset
            leds = self.leds @ R.T + t + rng.normal(size=self.leds.shape) * self.led_noise
            out[k] = rigid_fit(leds, self.leds).T_a_b
        return out
