"""Independent safety monitors, each on its own signal, and the stale-tracking threshold.

Each monitor watches one signal per camera frame and returns a typed :class:`MonitorResult`;
none reads another's output or the controller's state:

- :class:`CameraPoseMonitor` — the camera pose in the robot base, frame by frame.  Every
  tool-marker frame gives ``T_base_cam,k = T_base_flange(q_k) · T_flange_tool ·
  T_cam_tool,k⁻¹``; a bump of the camera is a *step* in it.  The step is measured against the
  mean of the last ``window`` accepted frames, where it matters: as the displacement of the
  tool marker (~0.1 m from the site) that the step implies, across and along the camera ray.  One
  frame beyond the thresholds is *suspect* (hold at once, within that frame); ``confirm``
  consecutive ones *latch* the monitor: the arm must not move again until the camera is
  re-registered (:meth:`CameraPoseMonitor.reregister`).  Suspect frames are never folded into
  the camera estimate (:attr:`MonitorResult.ok` is False for them).
- :class:`ToolTipMonitor` — the optically tracked tool tip (through the camera estimate)
  against the kinematic tip, averaged over a window: a persistent discrepancy (a bump too
  small for one frame, the tool marker loose on the flange).
- :class:`PatientJerkMonitor` — the patient marker against its recent motion: its
  acceleration from a quadratic fit over the last frames, beyond a threshold.
- :func:`stale_threshold` — the stale time from the tracker's latency and frame period:
  ``latency + (1 + missed_frames)·period + margin``.

Units: m, rad, s.
"""

from __future__ import annotations

import abc
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from planning.errors import InputError
from planning.se3 import Array, rotation_distance


@dataclass(frozen=True)
class MonitorResult:
    """One monitor's verdict on one sample.

    name: the monitor.  t: the sample's time [s].  ok: the sample is within the thresholds.
    value: the figure tested (m, or m/s² for the jerk monitor).  threshold: its limit.
    latched: the monitor is latched (a persistent fault: no motion until it is cleared).
    """

    name: str
    t: float
    ok: bool
    value: float
    threshold: float
    latched: bool = False

    @property
    def message(self) -> str:
        """Human-readable verdict."""
        state = "latched" if self.latched else ("ok" if self.ok else "suspect")
        return f"{self.name}: {state} ({self.value:.4g} vs {self.threshold:.4g})"


class Monitor(abc.ABC):
    """A monitor of one signal (module docstring)."""

    name: str = "monitor"

    def __init__(self) -> None:
        self.latched = False
        self.last: MonitorResult | None = None
        self.detections = 0  # samples beyond the thresholds

    @property
    @abc.abstractmethod
    def signal(self) -> str:
        """The one signal the monitor watches."""

    @property
    def ok(self) -> bool:
        """No fault now: not latched and the last sample within the thresholds."""
        return not self.latched and (self.last is None or self.last.ok)

    def _result(self, t: float, ok: bool, value: float, threshold: float) -> MonitorResult:
        if not ok:
            self.detections += 1
        self.last = MonitorResult(self.name, float(t), ok, float(value), threshold, self.latched)
        return self.last

    def reset(self) -> None:
        """Forget the history and clear a latch (after the operator's intervention)."""
        self.latched = False
        self.last = None
        self._clear()

    def _clear(self) -> None:  # noqa: B027 - optional hook
        """Subclasses forget their own history here."""


def _positive(value: float, name: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise InputError(field=name, value=value, expected="a finite value > 0")
    return v


class CameraPoseMonitor(Monitor):
    """Steps of ``T_base_cam`` frame by frame (module docstring).

    The step at the marker is split across and along the camera's ray to it: a stereo
    camera's noise is several times larger along the ray (in the loop at 0.1 px: across
    0.05 mm median, 0.10 mm max per frame; along 0.2 mm median, 0.8 mm max; the per-frame
    rotation 0.2° median, so the rotation's step is seen through the marker's displacement:
    0.05° over the 0.65 m camera distance moves it 0.57 mm across the ray).

    Args:
        position_threshold: step across the ray [m] (2.5× the largest noise seen).
        ray_threshold: step along the ray [m].
        angle_threshold: step of the camera's rotation [rad] (a gross check only: one frame's
            rotation noise reaches 1.3° in the loop).
        warmup: accepted frames before the first test.
        window: accepted frames in the reference mean.
        confirm: consecutive suspect frames that latch.
    """

    name = "camera_pose"

    @property
    def signal(self) -> str:
        return "T_base_cam from each tool-marker frame"

    def __init__(
        self,
        position_threshold: float = 2.5e-4,
        ray_threshold: float = 1.5e-3,
        angle_threshold: float = math.radians(3.0),
        window: int = 10,
        confirm: int = 2,
        warmup: int = 3,
    ) -> None:
        super().__init__()
        self.position_threshold = _positive(position_threshold, "position_threshold")
        self.ray_threshold = _positive(ray_threshold, "ray_threshold")
        self.angle_threshold = _positive(angle_threshold, "angle_threshold")
        if not (
            isinstance(window, int) and window >= 1 and isinstance(confirm, int) and confirm >= 1
        ):
            raise InputError(field="window/confirm", value=(window, confirm), expected="ints ≥ 1")
        self.window, self.confirm, self.warmup = window, confirm, min(int(warmup), window)
        self._frames: deque[Array] = deque(maxlen=window)
        self._suspect = 0
        self.components = (0.0, 0.0)  # the last step across / along the camera ray [m]

    def reference(self) -> Array | None:
        """The mean of the recent accepted frames (4×4), or ``None`` before any."""
        if not self._frames:
            return None
        T = np.eye(4)
        R = np.mean([F[:3, :3] for F in self._frames], axis=0)
        U, _, Vt = np.linalg.svd(R)
        T[:3, :3] = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
        T[:3, 3] = np.mean([F[:3, 3] for F in self._frames], axis=0)
        return T

    def update(self, t: float, T_base_cam: Array, p_cam_marker: Array) -> MonitorResult:
        """One tool-marker frame: the camera pose it gives (4×4) and the marker's position in
        ``cam`` [m]."""
        ref = self.reference()
        if ref is None or len(self._frames) < self.warmup:
            self._frames.append(np.array(T_base_cam, dtype=float))
            return self._result(t, True, 0.0, self.position_threshold)
        p = np.append(np.asarray(p_cam_marker, dtype=float), 1.0)
        d = ref[:3, :3].T @ (T_base_cam @ p - ref @ p)[:3]  # the step at the marker, in cam
        ray = p[:3] / np.linalg.norm(p[:3])
        along = float(d @ ray)
        across = float(np.linalg.norm(d - along * ray))
        self.components = (across, abs(along))
        angle = rotation_distance(T_base_cam, ref)
        ok = (
            across <= self.position_threshold
            and abs(along) <= self.ray_threshold
            and angle <= self.angle_threshold
        )
        if ok:
            self._suspect = 0
            if not self.latched:
                self._frames.append(np.array(T_base_cam, dtype=float))
        else:
            self._suspect += 1
            if self._suspect >= self.confirm:
                self.latched = True
        return self._result(t, ok, across, self.position_threshold)

    def _clear(self) -> None:
        self._frames.clear()
        self._suspect = 0

    def reregister(self, T_base_cam: Array | None = None) -> None:
        """The camera was re-registered to the base: clear the latch; the reference restarts
        (from ``T_base_cam`` when given)."""
        self.reset()
        if T_base_cam is not None:
            self._frames.append(np.array(T_base_cam, dtype=float))


class ToolTipMonitor(Monitor):
    """The optically tracked tip against the kinematic tip, in ``base`` [m]: the mean of their
    difference (a vector) over the last ``window`` frames, so that the per-frame noise (the
    tool marker's orientation noise over its lever to the tip: up to 1.4 mm in the loop)
    averages out and a persistent discrepancy shows.

    Args:
        threshold: largest accepted mean distance [m].
        window: frames averaged (15: 0.25 s at 60 Hz).
    """

    name = "tool_tip"

    @property
    def signal(self) -> str:
        return "optical tip − kinematic tip"

    def __init__(self, threshold: float = 7.5e-4, window: int = 15) -> None:
        super().__init__()
        self.threshold = _positive(threshold, "threshold")
        if not (isinstance(window, int) and window >= 1):
            raise InputError(field="window", value=window, expected="an integer ≥ 1")
        self._diff: deque[Array] = deque(maxlen=window)

    def _clear(self) -> None:
        self._diff.clear()

    def update(self, t: float, p_tip_optical: Array, p_tip_kinematic: Array) -> MonitorResult:
        """One frame: both tips in ``base`` [m]."""
        self._diff.append(np.asarray(p_tip_optical, float) - np.asarray(p_tip_kinematic, float))
        if len(self._diff) < self._diff.maxlen:
            return self._result(t, True, 0.0, self.threshold)
        d = float(np.linalg.norm(np.mean(self._diff, axis=0)))
        return self._result(t, d <= self.threshold, d, self.threshold)


class PatientJerkMonitor(Monitor):
    """The patient marker against its recent motion: its acceleration [m/s²], the curvature
    ``2 c₂`` of a least-squares quadratic ``p(t) = c₀ + c₁ t + c₂ t²`` through the last
    ``window`` frames.  Over 9 frames at 60 Hz the camera's noise (0.1 mm per frame) gives
    ~0.05 m/s²; breathing and drift stay below 0.01 m/s², and a 5 mm jerk in 0.1 s reaches
    ~2.5 m/s².

    Args:
        threshold: largest accepted acceleration [m/s²].
        window: frames in the fit (≥ 3).
    """

    name = "patient_jerk"

    @property
    def signal(self) -> str:
        return "the patient marker's position"

    def __init__(self, threshold: float = 0.8, window: int = 9) -> None:
        super().__init__()
        self.threshold = _positive(threshold, "threshold")
        if not (isinstance(window, int) and window >= 3):
            raise InputError(field="window", value=window, expected="an integer ≥ 3")
        self._hist: deque[tuple[float, Array]] = deque(maxlen=window)

    def _clear(self) -> None:
        self._hist.clear()

    def update(self, t: float, p_cam_patient: Array) -> MonitorResult:
        """One patient-marker frame: its reference point in ``cam`` [m]."""
        self._hist.append((float(t), np.array(p_cam_patient, dtype=float)))
        if len(self._hist) < self._hist.maxlen:
            return self._result(t, True, 0.0, self.threshold)
        ts = np.array([h[0] for h in self._hist])
        ts -= ts[-1]
        if np.ptp(ts) <= 0:
            return self._result(t, True, 0.0, self.threshold)
        V = np.stack([np.ones_like(ts), ts, ts * ts], axis=1)
        coef, *_ = np.linalg.lstsq(V, np.array([h[1] for h in self._hist]), rcond=None)
        value = float(np.linalg.norm(2.0 * coef[2]))
        return self._result(t, value <= self.threshold, value, self.threshold)


def stale_threshold(
    latency: float, period: float, missed_frames: int = 1, margin: float = 5e-3
) -> float:
    """The stale time [s]: the age a pose reaches with ``missed_frames`` frames lost in a row
    (``latency + (1 + missed_frames)·period``) plus a stated ``margin`` [s] for the latency's
    jitter.  At 20 ms and 60 Hz with one missed frame tolerated: 58.3 ms.

    Raises:
        InputError: a negative latency or margin, a period ≤ 0, a negative frame count.
    """
    if not (math.isfinite(latency) and latency >= 0):
        raise InputError(field="latency", value=latency, expected="≥ 0 s")
    _positive(period, "period")
    if not (isinstance(missed_frames, int) and missed_frames >= 0):
        raise InputError(field="missed_frames", value=missed_frames, expected="an integer ≥ 0")
    if not (math.isfinite(margin) and margin >= 0):
        raise InputError(field="margin", value=margin, expected="≥ 0 s")
    return float(latency + (1 + missed_frames) * period + margin)


__all__ = [
    "CameraPoseMonitor",
    "Monitor",
    "MonitorResult",
    "PatientJerkMonitor",
    "ToolTipMonitor",
    "stale_threshold",
]
