"""What a simulated freehand session leaves: its per-frame trace and its outcome's figures.

:func:`navigation.sim.freehand.run_session` records one :class:`TraceFrame` per camera frame
(the tracked and the true tip in ct, what the display showed, the hand's phase) and returns a
:class:`FreehandResult`: the drilled hole against the plan and the figures of the display
against the truth — the tracked tip's error (:meth:`FreehandResult.tracking_error`) and how
often the predicted 95 % bound held it (:meth:`FreehandResult.coverage_95`,
:meth:`FreehandResult.entry_covered`) — in file units for reports
(:meth:`FreehandResult.to_dict`).  Units: m, s, rad (mm and degrees in ``to_dict``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from navigation.guidance.guide import Guidance
from navigation.guidance.uncertainty import TipUncertainty
from navigation.markers.pose import MarkerPose
from navigation.sim.calibration import Calibration
from navigation.sim.hand_config import HandConfig
from planning import se3
from planning.outcome import HoleDeviation
from planning.se3 import Array


class TraceFrame(NamedTuple):
    """One camera frame of a session.

    t: capture time [s].  T_ct_tip_tracked: the tip in ct through the calibrated chain
    (None without guidance poses).  guidance: what the display showed (status, figures).
    T_ct_tip_true: the true tip in ct at ``t``.  phase: the hand's phase.
    poses: role → the tracked :class:`MarkerPose` (``tool``, ``patient``), raw.
    uncertainty: the tip's predicted uncertainty in ``path`` (None without guidance).
    """

    t: float
    T_ct_tip_tracked: Array | None
    guidance: Guidance
    T_ct_tip_true: Array
    phase: str
    poses: dict[str, MarkerPose]
    uncertainty: TipUncertainty | None = None


@dataclass(frozen=True)
class FreehandResult:
    """Outcome of one session.

    deviation: the drilled hole vs the plan (None when no hole was drilled).
    duration: simulated time [s]; wall_time: computing time [s].
    frames / frames_tracked / frames_lost: camera frames, with valid / invalid guidance.
    trace: per-frame :class:`TraceFrame`.  tip_path_ct: the TRUE tip path (N, 3) [m, ct].
    calibration: the calibrated chain.  phases: (start time [s], phase) of each phase.
    hand: the surgeon model used.  completed: the hand finished (retracted).
    T_ct_path: the planned path (for errors in the plan frame).
    """

    deviation: HoleDeviation | None
    duration: float
    frames: int
    frames_tracked: int
    frames_lost: int
    trace: list[TraceFrame] = field(repr=False)
    tip_path_ct: Array = field(repr=False)
    calibration: Calibration = field(repr=False)
    phases: tuple[tuple[float, str], ...] = ()
    hand: HandConfig = field(default_factory=HandConfig, repr=False)
    completed: bool = False
    wall_time: float = 0.0
    T_ct_path: Array | None = field(default=None, repr=False)

    def tracking_error(self, start: float = 0.0) -> Array:
        """Per-frame |tracked − true| tip position [m] for frames with a tracked tip after
        ``start`` [s] (the tracking + calibration + registration error the display shows)."""
        out = [
            float(np.linalg.norm(f.T_ct_tip_tracked[:3, 3] - f.T_ct_tip_true[:3, 3]))
            for f in self.trace
            if f.T_ct_tip_tracked is not None and f.t >= start
        ]
        return np.asarray(out)

    def _path_errors(self) -> list[tuple[TraceFrame, Array]]:
        """(frame, displayed − true tip in ``path`` [m]) for frames with an uncertainty."""
        if self.T_ct_path is None:
            return []
        R_path_ct = self.T_ct_path[:3, :3].T
        return [
            (f, R_path_ct @ (f.T_ct_tip_tracked[:3, 3] - f.T_ct_tip_true[:3, 3]))
            for f in self.trace
            if f.T_ct_tip_tracked is not None and f.uncertainty is not None
        ]

    def coverage_95(self) -> float:
        """Fraction of the frames with a prediction whose true display error lies inside the
        predicted 95 % ellipsoid (NaN without predictions)."""
        rows = self._path_errors()
        if not rows:
            return math.nan
        return float(np.mean([f.uncertainty.contains(e) for f, e in rows]))

    def entry_covered(self) -> bool | None:
        """Whether the display error lay inside the predicted 95 % bound at the entry: the
        first frame whose true tip reached the planned entry plane (None if none did)."""
        if self.T_ct_path is None:
            return None
        T_path_ct = se3.invert(self.T_ct_path)
        for f, e in self._path_errors():
            if (T_path_ct @ f.T_ct_tip_true)[2, 3] >= 0.0:
                return f.uncertainty.contains(e)
        return None

    def to_dict(self) -> dict[str, Any]:
        """Figures in file units (mm, degrees) for reports."""
        err = self.tracking_error()
        return {
            "deviation": None if self.deviation is None else self.deviation.to_dict(),
            "duration_s": self.duration,
            "frames": self.frames,
            "frames_tracked": self.frames_tracked,
            "frames_lost": self.frames_lost,
            "completed": self.completed,
            "tracked_tip_error_mm_mean": float(err.mean() * 1e3) if len(err) else None,
            "tracked_tip_error_mm_p95": float(np.percentile(err, 95) * 1e3) if len(err) else None,
            "coverage_95_frames": self.coverage_95(),
            "entry_covered": self.entry_covered(),
            "calibration": self.calibration.to_dict(),
            "phases": [{"t_s": t, "phase": p} for t, p in self.phases],
            "reaction_delay_s": self.hand.reaction_delay,
            "wall_time_s": self.wall_time,
        }


__all__ = ["FreehandResult", "TraceFrame"]
