"""Simulated motion of the patient's jaw during drilling — the one model, for the freehand
world (:mod:`navigation.sim.world`) and the robot world (:mod:`robot.sim.world`).

The paper's navigation tracks the patient marker on the stent every frame precisely because
the patient moves (paper II.A: ``F_CP`` is measured, not assumed).  A :class:`JawMotion`
gives the jaw's rigid displacement ``T_world_jaw(t)`` from its rest pose, a pure function
of time (any ``t`` in any order — the camera, the hand and the robot sample it at different
rates): a rotation vector ``rotation(t)`` [rad] about ``center`` [m] (in the jaw frame; e.g.
the condyles, or the site) followed by a translation ``translation(t)`` [m].  The *world*
frame is the jaw's rest frame: a pose in the camera is ``T_cam_jaw(t) = T_cam_jaw0 ·
T_world_jaw(t)``, in the robot base ``T_base_jaw(t) = T_base_jaw0 · T_world_jaw(t)``.

Cases:

* :class:`StaticJaw` — no motion;
* :class:`Drift` — constant velocity [m/s] and rotation rate [rad/s] (the head settling);
* :class:`Breathing` — sinusoidal displacement and nodding (peak vectors) at ~0.2–0.3 Hz;
* :class:`Wander` — smooth seeded random motion: a sum of sinusoids at 0.03–0.5 Hz with a
  1/√f spectrum, random directions and phases, scaled to an RMS [m];
* :class:`Jerk` — a sudden displacement ramped in over a duration (a cosine step) at ``t0``
  (swallowing, a cough);
* :class:`CompositeMotion` — several cases superposed: their rotation vectors and
  translations add (a small-motion model; the order does not matter).

:class:`navigation.sim.patient_motion.PatientMotion` bundles them as the standard sedated patient.

Units: m, rad, s, Hz.
"""

from __future__ import annotations

import abc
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


def vector_param(value: ArrayLike, name: str, limit: float, unit: str) -> Array:
    """A read-only finite 3-vector of norm ≤ ``limit`` (a scalar means along z); a copy,
    the caller's array stays writable."""
    arr = np.array(value, dtype=np.float64)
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


def scalar_param(value: float, name: str, lo: float, hi: float, what: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and lo <= v <= hi):
        raise InputError(field=name, value=value, expected=what)
    return v


def center_param(value: ArrayLike, name: str) -> Array:
    return vector_param(value, name, 2.0, "m")


_ZERO = center_param((0.0, 0.0, 0.0), "center")


class JawMotion(abc.ABC):
    """``T_world_jaw(t)``: the jaw's displacement from its rest pose at ``t`` [s] — a
    rotation ``rotation(t)`` [rad] about :attr:`center` [m], then ``translation(t)`` [m]."""

    #: centre of rotation in the jaw frame [m] (cases that rotate may set their own)
    center: Array = _ZERO

    @abc.abstractmethod
    def rotation(self, t: float) -> Array:
        """Rotation vector of the displacement at ``t`` [s] [rad]."""

    @abc.abstractmethod
    def translation(self, t: float) -> Array:
        """Translation of the displacement at ``t`` [s], after the rotation [m]."""

    @property
    @abc.abstractmethod
    def is_still(self) -> bool:
        """True when the motion is the identity at all times."""

    @property
    def rotates(self) -> bool:
        """False when :meth:`rotation` is zero at all times (:attr:`center` is moot)."""
        return True

    def T_world_jaw(self, t: float) -> Array:
        """The jaw's pose at ``t`` [s] in its rest frame (4×4, [m])."""
        if not math.isfinite(t):
            raise InputError(field="t", value=t, expected="a finite time [s]")
        R = exp_so3(self.rotation(t))
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = self.center - R @ self.center + self.translation(t)
        return T


class StaticJaw(JawMotion):
    """No motion."""

    def rotation(self, t: float) -> Array:
        return np.zeros(3)

    def translation(self, t: float) -> Array:
        return np.zeros(3)

    @property
    def is_still(self) -> bool:
        return True

    @property
    def rotates(self) -> bool:
        return False

    def T_world_jaw(self, t: float) -> Array:
        if not math.isfinite(t):
            raise InputError(field="t", value=t, expected="a finite time [s]")
        return np.eye(4)


@dataclass(frozen=True, eq=False)
class Drift(JawMotion):
    """Constant ``velocity`` [m/s] and ``angular_velocity`` (rotation-vector rate) [rad/s]
    about ``center`` [m].  ``t_start`` [s]: at rest until then (default 0); ``None``:
    drifting at all times, through the rest pose at ``t = 0``."""

    velocity: ArrayLike = (1e-4, 0.0, 0.0)
    angular_velocity: ArrayLike = (0.0, 0.0, 0.0)
    t_start: float | None = 0.0
    center: ArrayLike = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "velocity", vector_param(self.velocity, "Drift.velocity", MAX_VELOCITY, "m/s"))
        put(self, "angular_velocity", vector_param(self.angular_velocity, "Drift.angular_velocity",
                                              MAX_RATE, "rad/s"))  # fmt: skip
        put(self, "center", center_param(self.center, "Drift.center"))
        if self.t_start is not None:
            put(
                self,
                "t_start",
                scalar_param(self.t_start, "Drift.t_start", -1e6, 1e6, "a time [s]"),
            )

    def _elapsed(self, t: float) -> float:
        return t if self.t_start is None else max(0.0, t - self.t_start)

    def rotation(self, t: float) -> Array:
        return self.angular_velocity * self._elapsed(t)

    def translation(self, t: float) -> Array:
        return self.velocity * self._elapsed(t)

    @property
    def is_still(self) -> bool:
        return not (np.any(self.velocity) or np.any(self.angular_velocity))

    @property
    def rotates(self) -> bool:
        return bool(np.any(self.angular_velocity))


@dataclass(frozen=True, eq=False)
class Breathing(JawMotion):
    """``amplitude · sin(2π·frequency·t + phase)`` in translation [m] and ``angle_amplitude
    · sin(…)`` in rotation [rad] about ``center`` [m]; ``frequency`` [Hz], ``phase`` [rad]."""

    amplitude: ArrayLike = (0.0, 0.0, 3e-4)
    angle_amplitude: ArrayLike = (0.0, 0.0, 0.0)
    frequency: float = 0.25
    phase: float = 0.0
    center: ArrayLike = (0.0, 0.0, 0.0)
    _omega: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "amplitude", vector_param(self.amplitude, "Breathing.amplitude",
                                       MAX_DISPLACEMENT, "m"))  # fmt: skip
        put(self, "angle_amplitude", vector_param(self.angle_amplitude, "Breathing.angle_amplitude",
                                             MAX_ANGLE, "rad"))  # fmt: skip
        put(self, "frequency", scalar_param(self.frequency, "Breathing.frequency", 1e-3, 2.0,
                                       "0.001–2 Hz"))  # fmt: skip
        put(self, "phase", scalar_param(self.phase, "Breathing.phase", -1e3, 1e3, "a phase [rad]"))
        put(self, "center", center_param(self.center, "Breathing.center"))
        put(self, "_omega", 2 * math.pi * self.frequency)

    def rotation(self, t: float) -> Array:
        return self.angle_amplitude * math.sin(self._omega * t + self.phase)

    def translation(self, t: float) -> Array:
        return self.amplitude * math.sin(self._omega * t + self.phase)

    @property
    def is_still(self) -> bool:
        return not (np.any(self.amplitude) or np.any(self.angle_amplitude))

    @property
    def rotates(self) -> bool:
        return bool(np.any(self.angle_amplitude))


@dataclass(frozen=True, eq=False)
class Wander(JawMotion):
    """Smooth seeded random translation of RMS ``rms`` [m] (module docstring); ``seed``
    draws the components' frequencies, directions and phases."""

    rms: float = 5e-5
    seed: int = 0
    _basis: tuple[Array, Array, Array] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "rms", scalar_param(self.rms, "Wander.rms", 0.0, MAX_DISPLACEMENT,
                                                f"an RMS 0–{MAX_DISPLACEMENT:g} m"))  # fmt: skip
        if not isinstance(self.seed, (int, np.integer)):
            raise InputError(field="Wander.seed", value=self.seed, expected="an integer")
        rng = np.random.default_rng(int(self.seed))
        lo, hi = WANDER_BAND
        freqs = np.exp(rng.uniform(math.log(lo), math.log(hi), WANDER_COMPONENTS))
        dirs = rng.normal(size=(WANDER_COMPONENTS, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        amps = 1.0 / np.sqrt(freqs)
        amps *= math.sqrt(2.0) / math.sqrt(float(np.sum(amps**2)))  # unit RMS magnitude
        phases = rng.uniform(0.0, 2 * math.pi, WANDER_COMPONENTS)
        object.__setattr__(self, "_basis", (2 * math.pi * freqs, dirs * amps[:, None], phases))

    def rotation(self, t: float) -> Array:
        return np.zeros(3)

    def translation(self, t: float) -> Array:
        omega, vec, phase = self._basis
        return self.rms * (np.sin(omega * t + phase) @ vec)

    @property
    def is_still(self) -> bool:
        return self.rms == 0.0

    @property
    def rotates(self) -> bool:
        return False


@dataclass(frozen=True, eq=False)
class Jerk(JawMotion):
    """A sudden move of ``displacement`` [m] and ``rotvec`` [rad] (about ``center`` [m])
    starting at ``t0`` [s], ramped in over ``duration`` [s] by a cosine step, then kept."""

    t0: float
    displacement: ArrayLike = (0.0, 1e-3, 0.0)
    rotvec: ArrayLike = (0.0, 0.0, 0.0)
    duration: float = 0.05
    center: ArrayLike = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "t0", scalar_param(self.t0, "Jerk.t0", 0.0, 1e6, "a time ≥ 0 s"))
        put(self, "displacement", vector_param(self.displacement, "Jerk.displacement",
                                          MAX_DISPLACEMENT, "m"))  # fmt: skip
        put(self, "rotvec", vector_param(self.rotvec, "Jerk.rotvec", MAX_ANGLE, "rad"))
        put(self, "duration", scalar_param(self.duration, "Jerk.duration", 1e-3, 10.0,
                                      "a ramp time 0.001–10 s"))  # fmt: skip
        put(self, "center", center_param(self.center, "Jerk.center"))

    def ramp(self, t: float) -> float:
        """The fraction of the move done at ``t`` [s]: 0 before ``t0``, 1 after the ramp."""
        if t <= self.t0:
            return 0.0
        u = (t - self.t0) / self.duration
        return 1.0 if u >= 1.0 else 0.5 - 0.5 * math.cos(math.pi * u)

    def rotation(self, t: float) -> Array:
        return self.ramp(t) * self.rotvec

    def translation(self, t: float) -> Array:
        return self.ramp(t) * self.displacement

    @property
    def is_still(self) -> bool:
        return not (np.any(self.displacement) or np.any(self.rotvec))

    @property
    def rotates(self) -> bool:
        return bool(np.any(self.rotvec))


class CompositeMotion(JawMotion):
    """Several motions superposed: rotation vectors and translations add.  The parts that
    rotate must share one ``center`` (it becomes the composite's)."""

    def __init__(self, *motions: JawMotion) -> None:
        for i, m in enumerate(motions):
            if not isinstance(m, JawMotion):
                raise InputError(
                    field=f"motions[{i}]", value=type(m).__name__, expected="a JawMotion"
                )
        centers = [m.center for m in motions if m.rotates]
        for c in centers[1:]:
            if not np.array_equal(c, centers[0]):
                raise InputError(
                    field="center", value=c, expected=f"the parts' common centre {centers[0]}"
                )
        self.motions = tuple(motions)
        self.center = centers[0] if centers else _ZERO

    def _sum(self, t: float, rotation: bool) -> Array:
        if not self.motions:
            return np.zeros(3)
        get = (lambda m: m.rotation(t)) if rotation else (lambda m: m.translation(t))
        total = get(self.motions[0])
        for m in self.motions[1:]:
            total = total + get(m)
        return total

    def rotation(self, t: float) -> Array:
        return self._sum(t, rotation=True)

    def translation(self, t: float) -> Array:
        return self._sum(t, rotation=False)

    @property
    def is_still(self) -> bool:
        return all(m.is_still for m in self.motions)

    @property
    def rotates(self) -> bool:
        return any(m.rotates for m in self.motions)
