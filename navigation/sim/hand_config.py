"""The simulated surgeon's parameters (:class:`HandConfig`): reaction delay, the hand's
bandwidth, the display reading, tremor and drift, the feed — each with its default and its
source; :mod:`navigation.sim.hand` is the hand that uses them."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planning.errors import InputError


def _deg(x: float) -> float:
    return math.radians(x)


@dataclass(frozen=True)
class HandConfig:
    """The surgeon model (module docstring).  [m], [rad], [s], [Hz].

    reaction_delay: visual reaction time.  bandwidth_hz / damping: the hand's response.
    tremor_rms / angular_tremor_rms: 3-D RMS of the tremor; tremor_band: its band.
    drift_rms / angular_drift_rms / drift_time: RMS and correlation time of the drift.
    visual_smoothing: time constant of the perceived tip / axis.
    deadband / angle_deadband: smallest corrections made.
    approach_speed / approach_rate: speed limits of the reach.
    approach_height: the pre-entry point above the entry; hover: height while aligning.
    feed_rate / slow_feed_rate / slow_zone: drilling feed, slower within ``slow_zone`` of
    the planned depth.  stop_margin: stop when the displayed remaining depth ≤ this.
    lateral_tolerance / angle_tolerance: the feed pauses beyond these while drilling.
    align_lateral / align_angle: start drilling once within these for ``settle_time``.
    rest_time / dwell_time / phase_timeout: durations.
    retract_height / retract_speed: the withdrawal (out of the hole and this much above).
    """

    reaction_delay: float = 0.20
    bandwidth_hz: float = 1.5
    damping: float = 1.0
    tremor_rms: float = 0.15e-3
    tremor_band: tuple[float, float] = (8.0, 12.0)
    angular_tremor_rms: float = _deg(0.15)
    drift_rms: float = 0.25e-3
    angular_drift_rms: float = _deg(0.4)
    drift_time: float = 2.0
    visual_smoothing: float = 0.25
    deadband: float = 0.10e-3
    angle_deadband: float = _deg(0.3)
    approach_speed: float = 0.030
    approach_rate: float = _deg(30.0)
    approach_height: float = 5.0e-3
    hover: float = 1.0e-3
    feed_rate: float = 1.0e-3
    slow_feed_rate: float = 0.5e-3
    slow_zone: float = 0.8e-3
    stop_margin: float = 0.0
    lateral_tolerance: float = 0.8e-3
    angle_tolerance: float = _deg(3.0)
    align_lateral: float = 0.4e-3
    align_angle: float = _deg(1.5)
    settle_time: float = 0.25
    rest_time: float = 0.4
    dwell_time: float = 0.3
    phase_timeout: float = 3.0
    retract_height: float = 5.0e-3
    retract_speed: float = 10.0e-3

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if name == "tremor_band":
                lo, hi = value
                if not (0 < lo < hi):
                    raise InputError(field=name, value=value, expected="0 < low < high [Hz]")
                continue
            v = float(value)
            positive = name not in ("stop_margin", "tremor_rms", "angular_tremor_rms",
                                    "drift_rms", "angular_drift_rms", "deadband",
                                    "angle_deadband", "rest_time", "dwell_time", "hover")  # fmt: skip
            if not math.isfinite(v) or v < 0 or (positive and v == 0):
                raise InputError(
                    field=f"HandConfig.{name}", value=value,
                    expected="a finite value > 0" if positive else "a finite value ≥ 0",
                )  # fmt: skip
        if self.tremor_rms > 2e-3 or self.drift_rms > 5e-3 or self.feed_rate > 0.02:
            raise InputError(
                field="HandConfig", value=(self.tremor_rms, self.drift_rms, self.feed_rate),
                expected="metres and m/s (tremor ≤ 2 mm, drift ≤ 5 mm, feed ≤ 20 mm/s)",
            )  # fmt: skip

    @classmethod
    def randomized(cls, rng: np.random.Generator, **overrides: float) -> HandConfig:
        """A seeded surgeon: delay 150–250 ms, bandwidth 1–2 Hz, tremor 0.1–0.2 mm RMS,
        angular tremor 0.1–0.2°, drift 0.1–0.5 mm, feed 0.8–1.2 mm/s."""
        kw: dict[str, float] = {
            "reaction_delay": rng.uniform(0.15, 0.25),
            "bandwidth_hz": rng.uniform(1.0, 2.0),
            "tremor_rms": rng.uniform(0.10e-3, 0.20e-3),
            "angular_tremor_rms": _deg(rng.uniform(0.10, 0.20)),
            "drift_rms": rng.uniform(0.10e-3, 0.50e-3),
            "angular_drift_rms": _deg(rng.uniform(0.2, 0.6)),
            "feed_rate": rng.uniform(0.8e-3, 1.2e-3),
        }
        kw.update(overrides)
        return cls(**kw)  # type: ignore[arg-type]
