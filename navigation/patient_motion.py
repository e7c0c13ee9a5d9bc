"""Simulated motion of the patient's jaw during drilling (freehand and robot simulations).

The paper's navigation tracks the patient marker on the stent every frame precisely because
the patient moves (paper II.A: ``F_CP`` is measured, not assumed).  :class:`PatientMotion`
gives the jaw's rigid displacement ``T_world_jaw(t)`` relative to its rest pose, a pure
function of time (any ``t`` in any order — the camera, the hand and the robot sample it at
different rates), made of:

* **drift** — constant velocity [m/s] and a slow rotation [rad/s] (the head settling);
* **breathing** — a sinusoidal displacement (peak amplitude vector [m]) and optional nodding
  (peak rotation vector [rad]) at ~0.2–0.3 Hz;
* **wander** — smooth seeded random motion: a sum of sinusoids at 0.03–0.5 Hz with a 1/√f
  spectrum, random directions and phases, scaled to the RMS ``wander`` [m];
* **jerk** — an optional sudden displacement [m] ramped in over ``jerk_duration`` [s]
  (a cosine step) at ``jerk_time`` [s] (swallowing, a cough).

Rotations are about ``center`` [m] (in the jaw frame; e.g. the condyles, or the site) and
are the exponential of the summed rotation vectors.  The *world* frame is the jaw's rest
frame, so ``T_world_jaw(t)`` is the identity for :meth:`PatientMotion.still` and a pose in
the camera is ``T_cam_jaw(t) = T_cam_jaw0 · T_world_jaw(t)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from planning.errors import InputError, ShapeError, UnitsError
from planning.se3 import Array, exp_so3

#: Plausibility limits (beyond them the value was probably given in mm or degrees).
MAX_VELOCITY = 0.01  #: [m/s]
MAX_RATE = 0.1  #: [rad/s]
MAX_DISPLACEMENT = 0.05  #: [m]
MAX_ANGLE = 0.3  #: [rad]
#: Frequencies [Hz] and number of the wander components.
WANDER_BAND = (0.03, 0.5)
WANDER_COMPONENTS = 6


def _vector(value: ArrayLike, name: str, limit: float, unit: str) -> Array:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.array([0.0, 0.0, float(arr)])
    if arr.shape != (3,):
        raise ShapeError(field=name, value=f"shape {arr.shape}", expected="a 3-vector")
    if not np.all(np.isfinite(arr)):
        raise InputError(field=name, value=arr, expected="finite values")
    if float(np.linalg.norm(arr)) > limit:
        raise UnitsError(field=name, value=arr, expected=f"|{name}| ≤ {limit:g} {unit}")
    arr.setflags(write=False)
    return arr


def _scalar(value: float, name: str, lo: float, hi: float, what: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and lo <= v <= hi):
        raise InputError(field=name, value=value, expected=what)
    return v


@dataclass(frozen=True)
class PatientMotion:
    """Rigid jaw motion relative to its rest pose (module docstring).  SI units.

    drift_velocity: (3,) [m/s] in the world (rest jaw) frame.
    rotation_drift: (3,) rotation-vector rate [rad/s].
    breathing_amplitude: (3,) peak displacement [m] (a scalar means along z).
    breathing_rotation: (3,) peak rotation vector [rad].
    breathing_frequency: [Hz]; breathing_phase: [rad].
    wander: RMS [m] of the smooth random wander (0 = none).
    jerk_time: [s] or None; jerk_displacement: (3,) [m]; jerk_duration: ramp time [s].
    center: (3,) centre of rotation in the jaw frame [m].
    seed: seeds the wander's directions and phases.
    """

    drift_velocity: ArrayLike = (0.0, 0.0, 0.0)
    rotation_drift: ArrayLike = (0.0, 0.0, 0.0)
    breathing_amplitude: ArrayLike = (0.0, 0.0, 0.0)
    breathing_rotation: ArrayLike = (0.0, 0.0, 0.0)
    breathing_frequency: float = 0.25
    breathing_phase: float = 0.0
    wander: float = 0.0
    jerk_time: float | None = None
    jerk_displacement: ArrayLike = (0.0, 0.0, 0.0)
    jerk_duration: float = 0.15
    center: ArrayLike = (0.0, 0.0, 0.0)
    seed: int = 0
    _wander: tuple[Array, Array, Array] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "drift_velocity", _vector(self.drift_velocity, "drift_velocity",
                                            MAX_VELOCITY, "m/s"))  # fmt: skip
        put(self, "rotation_drift", _vector(self.rotation_drift, "rotation_drift",
                                            MAX_RATE, "rad/s"))  # fmt: skip
        put(self, "breathing_amplitude", _vector(self.breathing_amplitude,
                                                 "breathing_amplitude", MAX_DISPLACEMENT, "m"))  # fmt: skip
        put(self, "breathing_rotation", _vector(self.breathing_rotation,
                                                "breathing_rotation", MAX_ANGLE, "rad"))  # fmt: skip
        put(self, "jerk_displacement", _vector(self.jerk_displacement, "jerk_displacement",
                                               MAX_DISPLACEMENT, "m"))  # fmt: skip
        put(self, "center", _vector(self.center, "center", 2.0, "m"))
        put(self, "breathing_frequency", _scalar(self.breathing_frequency,
                                                 "breathing_frequency", 1e-3, 2.0, "0.001–2 Hz"))  # fmt: skip
        put(self, "breathing_phase", _scalar(self.breathing_phase, "breathing_phase",
                                             -1e3, 1e3, "a phase [rad]"))  # fmt: skip
        put(self, "wander", _scalar(self.wander, "wander", 0.0, MAX_DISPLACEMENT,
                                    f"an RMS 0–{MAX_DISPLACEMENT:g} m"))  # fmt: skip
        put(self, "jerk_duration", _scalar(self.jerk_duration, "jerk_duration", 1e-3, 10.0,
                                           "a ramp time 0.001–10 s"))  # fmt: skip
        if self.jerk_time is not None:
            put(self, "jerk_time", _scalar(self.jerk_time, "jerk_time", 0.0, 1e6, "a time ≥ 0 s"))
        if not isinstance(self.seed, (int, np.integer)):
            raise InputError(field="seed", value=self.seed, expected="an integer")
        rng = np.random.default_rng(int(self.seed))
        lo, hi = WANDER_BAND
        freqs = np.exp(rng.uniform(math.log(lo), math.log(hi), WANDER_COMPONENTS))
        dirs = rng.normal(size=(WANDER_COMPONENTS, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        amps = 1.0 / np.sqrt(freqs)
        amps *= math.sqrt(2.0) / math.sqrt(float(np.sum(amps**2)))  # unit RMS magnitude
        phases = rng.uniform(0.0, 2 * math.pi, WANDER_COMPONENTS)
        put(self, "_wander", (2 * math.pi * freqs, dirs * amps[:, None], phases))

    @classmethod
    def still(cls) -> PatientMotion:
        """No motion: ``T_world_jaw(t)`` is the identity."""
        return cls()

    @classmethod
    def typical(
        cls,
        seed: int = 0,
        *,
        drift: bool = True,
        breathing: bool = True,
        wander: bool = True,
        jerk: bool = False,
        duration: float = 15.0,
        center: ArrayLike = (0.0, 0.0, 0.0),
    ) -> PatientMotion:
        """A seeded, realistic motion of a sedated patient with a stent (drift 0.01–0.04
        mm/s and 0.002–0.01 °/s, breathing 0.05–0.2 mm at 0.2–0.3 Hz, wander 0.05 mm RMS
        and, with ``jerk``, a 0.5–1.5 mm jerk at a random time in ``duration`` [s])."""
        rng = np.random.default_rng(seed)

        def direction() -> Array:
            v = rng.normal(size=3)
            return v / np.linalg.norm(v)

        kw: dict[str, object] = {"center": center, "seed": int(rng.integers(2**31))}
        if drift:
            kw["drift_velocity"] = direction() * rng.uniform(0.01e-3, 0.04e-3)
            kw["rotation_drift"] = direction() * math.radians(rng.uniform(0.002, 0.01))
        if breathing:
            kw["breathing_amplitude"] = direction() * rng.uniform(0.05e-3, 0.2e-3)
            kw["breathing_rotation"] = direction() * math.radians(rng.uniform(0.0, 0.05))
            kw["breathing_frequency"] = rng.uniform(0.2, 0.3)
            kw["breathing_phase"] = rng.uniform(0.0, 2 * math.pi)
        if wander:
            kw["wander"] = 0.05e-3
        if jerk:
            kw["jerk_time"] = rng.uniform(0.2, 0.8) * duration
            kw["jerk_displacement"] = direction() * rng.uniform(0.5e-3, 1.5e-3)
            kw["jerk_duration"] = rng.uniform(0.1, 0.25)
        return cls(**kw)  # type: ignore[arg-type]

    @property
    def is_still(self) -> bool:
        """True when the motion is the identity at all times."""
        vecs = (self.drift_velocity, self.rotation_drift, self.breathing_amplitude,
                self.breathing_rotation)  # fmt: skip
        jerk = self.jerk_time is not None and bool(np.any(self.jerk_displacement))
        return not (any(np.any(v) for v in vecs) or self.wander > 0 or jerk)

    def _jerk(self, t: float) -> float:
        if self.jerk_time is None or t <= self.jerk_time:
            return 0.0
        u = (t - self.jerk_time) / self.jerk_duration
        return 1.0 if u >= 1.0 else 0.5 - 0.5 * math.cos(math.pi * u)

    def translation(self, t: float) -> Array:
        """The translation part of the displacement before the rotation about ``center`` [m]."""
        w = 2 * math.pi * self.breathing_frequency
        p = self.drift_velocity * t + self.breathing_amplitude * math.sin(
            w * t + self.breathing_phase
        )
        if self.wander > 0:
            omega, vec, phase = self._wander
            p = p + self.wander * (np.sin(omega * t + phase) @ vec)
        return p + self._jerk(t) * self.jerk_displacement

    def rotation(self, t: float) -> Array:
        """The rotation vector of the displacement at ``t`` [rad]."""
        w = 2 * math.pi * self.breathing_frequency
        return self.rotation_drift * t + self.breathing_rotation * math.sin(
            w * t + self.breathing_phase
        )

    def T_world_jaw(self, t: float) -> Array:
        """The jaw's pose at ``t`` [s] in its rest frame (4×4, [m]): a rotation about
        ``center`` followed by the translation."""
        if not math.isfinite(t):
            raise InputError(field="t", value=t, expected="a finite time [s]")
        R = exp_so3(self.rotation(t))
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = self.center - R @ self.center + self.translation(t)
        return T


__all__ = ["PatientMotion"]
