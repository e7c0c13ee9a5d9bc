"""What one step of the procedure does with the frames it is given, between the event that
starts it and the frame (or event) that completes it.

Each activity is built when its starting event arrives and then fed one frame at a time —
the marker poses of the frame, name → :class:`~navigation.markers.pose.MarkerPose`, from any
pose or frame source.  Results are case step results (mm, degrees — file units):

* :class:`Recognition` (steps 3–5): the marker ok in ``k`` frames in a row;
* :class:`TipCalibration` (steps 6–7): :class:`PivotCapture` — the ok poses of a pivot, or of
  the sleeve spin, and the count of each marker status — per attempt, calibrated (eq. 3);
* :class:`Digitization` (steps 8..): the digitizer on a bead, averaged over a still window by
  :class:`navigation.calibration.digitize.Digitizer` (paper eq. 2).

A step that cannot succeed raises the matching :class:`planning.errors.DentnavError`.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np

from navigation.calibration.digitize import Digitizer
from navigation.calibration.pivot import PivotResult
from navigation.markers.pose import MarkerPose, MarkerStatus
from navigation.procedure.calibration import PivotAttempts, fit_spin_axis, pivot_result_dict
from navigation.procedure.config import ProcedureConfig
from planning.errors import DigitizationError, TrackingError
from planning.se3 import Array

Poses = Mapping[str, MarkerPose]


def mm_list(v: Array) -> list[float]:
    """A vector [m] as a JSON list [mm] (rounded to 1 nm)."""
    return [round(float(x) * 1e3, 6) for x in np.ravel(v)]


def _count(counts: dict[str, int], key: str) -> None:
    counts[key] = counts.get(key, 0) + 1


def _pose(poses: Poses, name: str) -> MarkerPose:
    """The pose of marker ``name`` in a frame (``missing`` when the source does not list it)."""
    mp = poses.get(name)
    return mp if mp is not None else MarkerPose.missing(name)


class Recognition:
    """Steps 3–5: watch marker ``name`` (on ``role``, ``n_leds`` LEDs) until it is ok in
    ``config.recognise_consecutive`` frames in a row; :class:`TrackingError` after
    ``config.recognise_max_frames`` frames without."""

    def __init__(self, name: str, role: str, n_leds: int, config: ProcedureConfig) -> None:
        self.name, self.role, self.n_leds = name, role, n_leds
        self.need, self.max_frames = config.recognise_consecutive, config.recognise_max_frames
        self.run: list[MarkerPose] = []
        self.counts: dict[str, int] = {}
        self.first_seen: int | None = None
        self.frames = 0

    def feed(self, poses: Poses) -> dict[str, Any] | None:
        """One frame; the step result once recognised, else ``None``."""
        k, self.frames = self.frames, self.frames + 1
        mp = _pose(poses, self.name)
        _count(self.counts, mp.status.value)
        if mp.status is MarkerStatus.OK:
            self.first_seen = k if self.first_seen is None else self.first_seen
            self.run.append(mp)
            if len(self.run) == self.need:
                return self._result()
        else:
            self.run.clear()
        if self.frames >= self.max_frames:
            raise TrackingError(
                field=f"marker '{self.name}' ({self.role}) recognition",
                value=f"not ok in {self.need} consecutive frames "
                f"within {self.max_frames} frames ({self.counts})",
                expected="the marker in view, facing the camera",
            )
        return None

    def _result(self) -> dict[str, Any]:
        rms = np.array([p.rms for p in self.run])
        pos = np.mean([p.T_cam_marker[:3, 3] for p in self.run], axis=0)
        return {
            "marker": self.name,
            "role": self.role,
            "frames": self.frames,
            "first_ok_frame": self.first_seen,
            "consecutive_ok": len(self.run),
            "rms_mm": float(rms.mean() * 1e3),
            "rms_max_mm": float(rms.max() * 1e3),
            "leds_used": [int(i) for i in self.run[-1].leds_used],
            "n_leds": self.n_leds,
            "statuses": self.counts,
            "position_mm": mm_list(pos),
            "distance_mm": float(np.linalg.norm(pos) * 1e3),
        }


class PivotCapture:
    """Steps 6–7: the ok poses ``T_cam_marker`` of marker ``name`` over a pivot or a sleeve
    spin, and how often each status was seen."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.poses: list[Array] = []
        self.counts: dict[str, int] = {}

    def feed(self, poses: Poses) -> None:
        """One frame: its ok pose is captured, its status counted."""
        mp = _pose(poses, self.name)
        _count(self.counts, mp.status.value)
        if mp.status is MarkerStatus.OK:
            self.poses.append(mp.T_cam_marker)

    def stack(self) -> Array:
        """The captured poses (K, 4, 4) [m]."""
        return np.stack(self.poses) if self.poses else np.zeros((0, 4, 4))


class TipCalibration:
    """Steps 6–7 of one instrument (marker ``name``): pivot attempts until one calibrates
    (:class:`~navigation.procedure.calibration.PivotAttempts`), then, ``with_spin`` (the
    handpiece), the sleeve spin that gives the drill axis.  Frames go to the capture in
    progress (:attr:`capture`); between captures they are ignored."""

    def __init__(self, name: str, config: ProcedureConfig, with_spin: bool) -> None:
        self.name, self.with_spin = name, with_spin
        self.attempts = PivotAttempts(name, config.pivot_method, config.pivot_min_spread,
                                      config.seed, config.pivot_max_attempts)  # fmt: skip
        self.statuses: list[dict[str, int]] = []  #: per attempt
        self.capture: PivotCapture | None = None
        self.target: float | None = None
        self.tip: PivotResult | None = None  #: the calibrated pivot, waiting for the spin

    @property
    def waiting(self) -> str:
        if self.capture is not None:
            return "frames, then " + ("FinishSpin" if self.tip is not None else "FinishPivot")
        if self.tip is not None:
            return "StartSpin (the handpiece in its sleeve)"
        return "StartPivot (pivot again, wider)"

    def start_pivot(self, target: float | None) -> None:
        self.capture, self.target = PivotCapture(self.name), target

    def start_spin(self) -> None:
        self.capture = PivotCapture(self.name)

    def feed(self, poses: Poses) -> None:
        if self.capture is not None:
            self.capture.feed(poses)

    def finish_pivot(self) -> tuple[dict[str, Any] | None, str | None]:
        """Calibrate the captured pivot: ``(step result, None)`` when the step is complete,
        ``(None, None)`` when the spin comes next, ``(None, reason)`` when refused
        (:class:`~planning.errors.CalibrationError` once the attempts are used up)."""
        cap, self.capture = self.capture, None
        self.statuses.append(cap.counts)
        r = self.attempts.attempt(cap.stack(), self.target)
        if r is None:
            return None, self.attempts.attempts[-1].reason
        if self.with_spin:
            self.tip = r
            return None, None
        return self._result(r), None

    def finish_spin(self) -> dict[str, Any]:
        """The drill axis from the captured spin (:func:`fit_spin_axis`): the step result."""
        cap, self.capture = self.capture, None
        tip = self.tip.tip_offset
        return {**self._result(self.tip), **fit_spin_axis(cap.stack(), tip).to_dict(tip)}

    def _result(self, r: PivotResult) -> dict[str, Any]:
        out = {
            "marker": self.name,
            **pivot_result_dict(r, self.attempts.attempts, self.attempts.accepted),
        }
        for record, counts in zip(out["attempts"], self.statuses):
            record["statuses"] = counts
        return out


class Digitization:
    """Steps 8..: fiducial ``fiducial`` (``index``, 1-based) digitized with the digitizer
    tip ``p_dtip`` [m, marker frame]; ``approach`` frames were seen before the pedal."""

    def __init__(
        self,
        fiducial: str,
        index: int,
        p_dtip: Array,
        names: tuple[str, str],
        config: ProcedureConfig,
        approach: int = 0,
    ) -> None:
        self.fiducial, self.index, self.names = fiducial, index, names
        self.max_frames, self.frames, self.captured = config.digitize_max_frames, approach, 0
        self.digitizer = Digitizer(
            p_dtip, window=config.digitize_window, max_motion=config.digitize_max_motion,
            accepted=(MarkerStatus.OK, MarkerStatus.PARTIAL),
        )  # fmt: skip
        self.counts: dict[str, int] = {}
        self.refusals, self.last_reason = 0, ""
        # the digitizer's orientation in the patient frame over the window (its hold)
        self.holds: deque[Array | None] = deque(maxlen=config.digitize_window)

    def feed(self, poses: Poses) -> dict[str, Any] | None:
        """One frame; the step result once a still window is found, else ``None``;
        :class:`DigitizationError` after ``digitize_max_frames`` frames without."""
        self.frames += 1
        self.captured += 1
        pat, tip = (_pose(poses, n) for n in self.names)
        for mp in (pat, tip):
            _count(self.counts, f"{mp.name}:{mp.status.value}")
        self.digitizer.add(pat, tip)
        ok = pat.has_pose and tip.has_pose
        self.holds.append(pat.T_cam_marker[:3, :3].T @ tip.T_cam_marker[:3, :3] if ok else None)
        if self.digitizer.ready:
            try:
                return self._result()
            except DigitizationError as exc:
                self.refusals, self.last_reason = self.refusals + 1, str(exc)
        if self.captured >= self.max_frames:
            raise DigitizationError(
                field=f"PLM{self.index}",
                value=f"no still window in {self.max_frames} frames (last: {self.last_reason})",
                expected="the digitizer held still on the bead",
            )
        return None

    def _result(self) -> dict[str, Any]:
        point = self.digitizer.result()
        return {
            "fiducial": self.fiducial,
            "point_mm": mm_list(point.point),
            "jitter_rms_mm": float(point.jitter_rms * 1e3),
            "jitter_max_mm": float(point.jitter_max * 1e3),
            "n_frames": point.n_frames,
            "frames": self.frames,
            "refused_windows": self.refusals,
            "statuses": self.counts,
            **self._hold(),
        }

    def _hold(self) -> dict[str, Any]:
        """``R_patient_digitizer``: the window's mean digitizer orientation in the patient
        frame, re-orthonormalised (what carries a tip-calibration error to the point)."""
        Rs = [R for R in self.holds if R is not None]
        if not Rs:
            return {}
        U, _, Vt = np.linalg.svd(np.mean(Rs, axis=0))
        R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
        return {"R_patient_digitizer": [[round(float(x), 9) for x in row] for row in R]}


__all__ = ["Digitization", "PivotCapture", "Poses", "Recognition", "TipCalibration", "mm_list"]
