"""Patient (jaw) motion for the simulation, as a function of time.

A :class:`JawMotion` gives the displacement ``T_jaw0_jaw(t)`` of the jaw from its nominal
pose (rotations about the jaw frame's origin, i.e. the implant site); the world applies
``T_base_jaw(t) = T_base_jaw0 · T_jaw0_jaw(t)``.  Cases:

- :class:`StaticJaw` — no motion;
- :class:`Drift` — slow constant-velocity drift (a patient relaxing into the chair);
- :class:`Breathing` — sinusoidal oscillation (breathing / swallowing-like, ~0.25 Hz);
- :class:`Jerk` — a sudden displacement at ``t0`` over ``duration`` (smoothstep profile);
- :class:`CompositeMotion` — several of the above composed in order.

Units: m, rad, s.  Magnitudes of the defaults: 0.1 mm/s drift, 0.3 mm breathing amplitude,
1 mm jerk in 50 ms.
"""

from __future__ import annotations

import abc
import math

import numpy as np
from numpy.typing import ArrayLike

from planning.errors import InputError
from planning.se3 import Array, as_array, exp_so3


def from_rotvec(rotvec: Array, translation: Array) -> Array:
    """4×4 transform from a rotation vector [rad] (Rodrigues) and a translation [m] — scalar
    arithmetic, since this runs every 1 ms simulation step (scipy's Rotation costs ~30 µs)."""
    T = np.eye(4)
    T[:3, 3] = translation
    T[:3, :3] = exp_so3(rotvec)
    return T


class JawMotion(abc.ABC):
    """``T_jaw0_jaw(t)``: jaw displacement from its nominal pose at time ``t`` [s]."""

    @abc.abstractmethod
    def displacement(self, t: float) -> Array:
        """4×4 displacement at ``t`` [s]."""


class StaticJaw(JawMotion):
    def displacement(self, t: float) -> Array:
        return np.eye(4)


class Drift(JawMotion):
    """Constant linear [m/s] and angular [rad/s] velocity from ``t_start`` [s]."""

    def __init__(
        self,
        velocity: ArrayLike = (1e-4, 0.0, 0.0),
        angular_velocity: ArrayLike = (0.0, 0.0, 0.0),
        t_start: float = 0.0,
    ) -> None:
        self.velocity = as_array(velocity, (3,), "Drift.velocity")
        self.angular_velocity = as_array(angular_velocity, (3,), "Drift.angular_velocity")
        self.t_start = float(t_start)

    def displacement(self, t: float) -> Array:
        s = max(0.0, t - self.t_start)
        return from_rotvec(self.angular_velocity * s, self.velocity * s)


class Breathing(JawMotion):
    """``a·sin(2π t / period + phase)`` in translation [m] and rotation [rad]."""

    def __init__(
        self,
        amplitude: ArrayLike = (0.0, 0.0, 3e-4),
        angle_amplitude: ArrayLike = (0.0, 0.0, 0.0),
        period: float = 4.0,
        phase: float = 0.0,
    ) -> None:
        self.amplitude = as_array(amplitude, (3,), "Breathing.amplitude")
        self.angle_amplitude = as_array(angle_amplitude, (3,), "Breathing.angle_amplitude")
        if not (math.isfinite(period) and period > 0):
            raise InputError(field="Breathing.period", value=period, expected="> 0 s")
        self.period = float(period)
        self.phase = float(phase)

    def displacement(self, t: float) -> Array:
        s = math.sin(2.0 * math.pi * t / self.period + self.phase)
        return from_rotvec(self.angle_amplitude * s, self.amplitude * s)


class Jerk(JawMotion):
    """A sudden move of ``translation`` [m] and ``rotvec`` [rad] starting at ``t0`` [s],
    completed after ``duration`` [s] (smoothstep 3s² − 2s³), then kept."""

    def __init__(
        self,
        t0: float,
        translation: ArrayLike = (0.0, 1e-3, 0.0),
        rotvec: ArrayLike = (0.0, 0.0, 0.0),
        duration: float = 0.05,
    ) -> None:
        self.t0 = float(t0)
        self.translation = as_array(translation, (3,), "Jerk.translation")
        self.rotvec = as_array(rotvec, (3,), "Jerk.rotvec")
        if not (math.isfinite(duration) and duration > 0):
            raise InputError(field="Jerk.duration", value=duration, expected="> 0 s")
        self.duration = float(duration)

    def displacement(self, t: float) -> Array:
        s = min(1.0, max(0.0, (t - self.t0) / self.duration))
        s = s * s * (3.0 - 2.0 * s)
        return from_rotvec(self.rotvec * s, self.translation * s)


class CompositeMotion(JawMotion):
    """``M_1(t) · M_2(t) · …``."""

    def __init__(self, *motions: JawMotion) -> None:
        self.motions = motions

    def displacement(self, t: float) -> Array:
        T = np.eye(4)
        for m in self.motions:
            T = T @ m.displacement(t)
        return T
