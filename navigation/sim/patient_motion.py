"""The standard sedated patient as one motion: drift + breathing + wander (+ jerk).

:class:`PatientMotion` superposes the cases of :mod:`navigation.sim.jaw_motion` by flat
parameters — what the freehand world (:mod:`navigation.sim.world`), the campaigns and the robot
scene configure — with :meth:`PatientMotion.still` and the seeded, clinically sized
:meth:`PatientMotion.typical`.  The cases are re-exported here.  Units: m, rad, s, Hz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from navigation.sim.jaw_motion import (
    MAX_ANGLE,
    MAX_DISPLACEMENT,
    MAX_RATE,
    MAX_VELOCITY,
    Breathing,
    CompositeMotion,
    Drift,
    JawMotion,
    Jerk,
    StaticJaw,
    Wander,
    center_param,
    scalar_param,
    vector_param,
)
from planning.errors import InputError
from planning.se3 import Array


@dataclass(frozen=True)
class PatientMotion(JawMotion):
    """The standard sedated patient: ``Drift + Breathing (+ Wander) (+ Jerk)`` superposed,
    by flat parameters.  SI units.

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
    _parts: CompositeMotion = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        put = object.__setattr__
        # validated under the flat names first (the cases would name their own fields)
        put(self, "drift_velocity", vector_param(self.drift_velocity, "drift_velocity",
                                            MAX_VELOCITY, "m/s"))  # fmt: skip
        put(self, "rotation_drift", vector_param(self.rotation_drift, "rotation_drift",
                                            MAX_RATE, "rad/s"))  # fmt: skip
        put(self, "breathing_amplitude", vector_param(self.breathing_amplitude,
                                                 "breathing_amplitude", MAX_DISPLACEMENT, "m"))  # fmt: skip
        put(self, "breathing_rotation", vector_param(self.breathing_rotation,
                                                "breathing_rotation", MAX_ANGLE, "rad"))  # fmt: skip
        put(self, "jerk_displacement", vector_param(self.jerk_displacement, "jerk_displacement",
                                               MAX_DISPLACEMENT, "m"))  # fmt: skip
        put(self, "center", center_param(self.center, "center"))
        put(self, "breathing_frequency", scalar_param(self.breathing_frequency,
                                                 "breathing_frequency", 1e-3, 2.0, "0.001–2 Hz"))  # fmt: skip
        put(self, "breathing_phase", scalar_param(self.breathing_phase, "breathing_phase",
                                             -1e3, 1e3, "a phase [rad]"))  # fmt: skip
        put(self, "wander", scalar_param(self.wander, "wander", 0.0, MAX_DISPLACEMENT,
                                    f"an RMS 0–{MAX_DISPLACEMENT:g} m"))  # fmt: skip
        put(self, "jerk_duration", scalar_param(self.jerk_duration, "jerk_duration", 1e-3, 10.0,
                                           "a ramp time 0.001–10 s"))  # fmt: skip
        if self.jerk_time is not None:
            put(
                self,
                "jerk_time",
                scalar_param(self.jerk_time, "jerk_time", 0.0, 1e6, "a time ≥ 0 s"),
            )
        if not isinstance(self.seed, (int, np.integer)):
            raise InputError(field="seed", value=self.seed, expected="an integer")
        c = self.center
        parts: list[JawMotion] = [
            Drift(self.drift_velocity, self.rotation_drift, t_start=None, center=c),
            Breathing(self.breathing_amplitude, self.breathing_rotation,
                      self.breathing_frequency, self.breathing_phase, center=c),
        ]  # fmt: skip
        if self.wander > 0:
            parts.append(Wander(self.wander, int(self.seed)))
        if self.jerk_time is not None:
            parts.append(Jerk(self.jerk_time, self.jerk_displacement, duration=self.jerk_duration))
        put(self, "_parts", CompositeMotion(*parts))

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
    def parts(self) -> tuple[JawMotion, ...]:
        """The superposed cases (drift, breathing, then wander and jerk when present)."""
        return self._parts.motions

    def rotation(self, t: float) -> Array:
        return self._parts.rotation(t)

    def translation(self, t: float) -> Array:
        return self._parts.translation(t)

    @property
    def is_still(self) -> bool:
        return self._parts.is_still

    @property
    def rotates(self) -> bool:
        return self._parts.rotates


__all__ = [
    "Breathing",
    "CompositeMotion",
    "Drift",
    "JawMotion",
    "Jerk",
    "PatientMotion",
    "StaticJaw",
    "Wander",
]
