"""The camera–robot clock offset, estimated and applied online once the approach has made it
observable.

:func:`robot.clock_offset.estimate_clock_offset` needs a motion with a start and a stop seen
both ways: the kinematic tip at the control rate and the fused axis's optical tips at the
camera's.  The approach is such a motion.  :class:`ClockSync` logs the controller model's
tip on every tick from ``2·max_offset`` before the approach's start to as long after its end (robot clock;
the model, never the arm as built: the stop must lie inside the log whatever the offset),
then fits the offset to the fused axis's frames of that approach and gives it to :meth:`robot.tracked_axis.TrackedAxis.set_clock_offset` when
the motion made it observable — from then on every tracked stamp is taken on the robot's
clock (marker ages, the patient filter's prediction).  It runs in the controller's tick, so
the trial and the live station both apply it.

It estimates once per session (a retry's approach does not re-estimate: the clock's offset
does not change between holes).  ``max_offset`` [s] bounds the search: an unsynchronised
camera on a host whose clock is disciplined by NTP/PTP stays within tens of milliseconds
(:class:`ClockSyncConfig`).  Units: m, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from planning.errors import DentnavError, InputError
from robot.clock_offset import ClockOffsetEstimate, estimate_clock_offset
from robot.supervisor_types import State
from robot.tracked_axis import MAX_CLOCK_OFFSET, TrackedAxis


@dataclass(frozen=True)
class ClockSyncConfig:
    """``max_offset`` [s]: the search's half-range — 50 ms, the range the simulated error
    model allows for an unsynchronised camera (``camera_clock_offset_ms``), within what
    :meth:`TrackedAxis.set_clock_offset` accepts.  ``step`` [s]: the search grid (a
    parabola refines it).  ``min_speed`` [m/s]: the mean tip speed below which the offset is
    not observable."""

    max_offset: float = 0.05
    step: float = 2.5e-4
    min_speed: float = 5e-3

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_offset) and 0 < self.max_offset <= MAX_CLOCK_OFFSET):
            raise InputError(
                field="max_offset", value=self.max_offset,
                expected=f"in (0, {MAX_CLOCK_OFFSET}] s",
            )  # fmt: skip
        if not (math.isfinite(self.step) and 0 < self.step < self.max_offset):
            raise InputError(field="step", value=self.step, expected="0 < step < max_offset [s]")
        if not (math.isfinite(self.min_speed) and self.min_speed >= 0):
            raise InputError(field="min_speed", value=self.min_speed, expected="≥ 0 [m/s]")


class ClockSync:
    """Logs the approach and applies the estimated clock offset ``2·max_offset`` after it
    ends (module docstring).  ``fused``: the fused axis (:class:`robot.tip_fusion.FusedAxis`,
    whose ``history`` holds each frame's stamp ``t`` and optical tip ``p_optical``), or
    ``None`` — nothing to estimate from."""

    def __init__(
        self, tracked: TrackedAxis, fused: Any | None, config: ClockSyncConfig | None = None
    ) -> None:
        self.tracked = tracked
        self.fused = fused
        self.config = config or ClockSyncConfig()
        self._times: list[float] = []
        self._tips: list[np.ndarray] = []
        self._t_start: float | None = None  # the approach's first tick [s]
        self._t_stop: float | None = None  # the approach's last tick [s]
        #: the estimate (``None`` until the first align after an approach, or on failure)
        self.estimate: ClockOffsetEstimate | None = None
        #: why no estimate was made (the estimator's message), or ``None``
        self.error: str | None = None
        #: whether the estimate was applied to the tracked axis
        self.applied = False
        self.done = False

    def tick(self, t: float, state: State, p_kinematic: ArrayLike) -> None:
        """One control tick at robot time ``t`` [s] in ``state``, with the controller model's
        tip ``p_kinematic`` [m, base] after the tick."""
        if self.done or self.fused is None:
            return
        if state is State.APPROACH:
            if self._t_start is None:
                self._t_start = float(t)
            self._t_stop = None
        elif self._t_start is not None and self._t_stop is None:
            self._t_stop = self._times[-1]
        self._times.append(float(t))
        self._tips.append(np.array(p_kinematic, dtype=float).reshape(3))
        span = 2.0 * self.config.max_offset
        if self._t_start is None:  # before the approach: keep the last ``span`` only
            while self._times[0] < t - span:
                del self._times[0], self._tips[0]
        elif self._t_stop is not None and t >= self._t_stop + span:
            self.done = True
            self._estimate(self._t_start, self._t_stop)

    def _estimate(self, t0: float, t1: float) -> None:
        frames = [h for h in self.fused.history if t0 <= h.t <= t1]
        c = self.config
        try:
            est = estimate_clock_offset(
                [h.t for h in frames],
                np.array([h.p_optical for h in frames], dtype=float).reshape(-1, 3), self._times,
                np.array(self._tips), max_offset=c.max_offset, step=c.step,
                min_speed=c.min_speed,
            )  # fmt: skip
        except DentnavError as exc:
            self.error = str(exc)
            return
        finally:
            self._times, self._tips = [], []
        self.estimate = est
        if est.observable:
            self.tracked.set_clock_offset(est.offset)
            self.applied = True

    def figures(self) -> dict[str, Any]:
        """The estimate in file units (:meth:`ClockOffsetEstimate.to_dict`) and whether it was
        applied; the error instead when it failed; empty before the estimate."""
        if self.estimate is not None:
            return {**self.estimate.to_dict(), "applied": self.applied}
        return {} if self.error is None else {"error": self.error}


__all__ = ["ClockSync", "ClockSyncConfig"]
