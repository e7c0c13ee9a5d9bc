"""Digitization of a point with the tracked digitizer, paper eq. 2.

The digitizer tip ``p_dtip`` (its marker frame, from pivot calibration) is rested on a
point (a fiducial PLM on the stent) and expressed in the patient-marker frame::

    p_patient = inv(T_cam_patient) · T_cam_digitizer · p_dtip          (eq. 2, F_PLM1)

Each frame gives one point; the reported point is their mean over a short window (default
10 frames ≈ 0.2 s at 48 FPS) while the digitizer is held still.  The *jitter* is the spread
of the per-frame points about that mean (RMS and max distance [m]).  Motion is judged in the
patient frame, so a jaw that moves together with the resting digitizer does not count, while
a sliding tip or a noisy pose does.

:class:`Digitizer` accumulates :class:`~navigation.markers.pose.MarkerPose` pairs frame by
frame; :func:`digitize` does the same from arrays of poses.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from navigation.markers.pose import MarkerPose, MarkerStatus, parse_statuses
from planning import se3
from planning.errors import DigitizationError, InputError, ShapeError
from planning.se3 import Array

#: Default largest distance [m] of a per-frame point from the window mean.
DEFAULT_MAX_MOTION = 0.5e-3
#: Default window length [frames].
DEFAULT_WINDOW = 10


class DigitizedPoint(NamedTuple):
    """A digitized point in the patient-marker frame.

    ``point`` [m] is the window mean of eq. 2; ``points`` (n, 3) [m] the per-frame values;
    ``jitter_rms`` / ``jitter_max`` [m] the RMS / largest distance of ``points`` from
    ``point``; ``timestamp`` [s] that of the last frame.
    """

    point: Array
    points: Array
    jitter_rms: float
    jitter_max: float
    timestamp: float

    @property
    def n_frames(self) -> int:
        return len(self.points)


def tip_in_patient(
    T_cam_patient: ArrayLike, T_cam_digitizer: ArrayLike, p_dtip: ArrayLike
) -> Array:
    """Eq. 2 for one frame (4×4 inputs) or a stack (N, 4, 4): ``p_patient`` [m], (3,) or (N, 3)."""
    tip = se3.as_array(p_dtip, (3,), "p_dtip")
    Tp = np.asarray(T_cam_patient, dtype=np.float64)
    Td = np.asarray(T_cam_digitizer, dtype=np.float64)
    single = Tp.ndim == 2
    if single:
        Tp, Td = Tp[None], Td[None]
    for name, stack in (("T_cam_patient", Tp), ("T_cam_digitizer", Td)):
        if stack.ndim != 3 or stack.shape[1:] != (4, 4):
            raise ShapeError(field=name, value=f"shape {stack.shape}", expected="4×4 or (N, 4, 4)")
    if Tp.shape != Td.shape:
        raise ShapeError(
            field="T_cam_digitizer",
            value=f"{len(Td)} poses",
            expected=f"{len(Tp)} poses like T_cam_patient",
        )
    for name, stack in (("T_cam_patient", Tp), ("T_cam_digitizer", Td)):
        for k, T in enumerate(stack):
            se3.validate_transform(T, f"{name}[{k}]" if not single else name)
    q_cam = Td[:, :3, :3] @ tip + Td[:, :3, 3]
    out = np.einsum("kji,kj->ki", Tp[:, :3, :3], q_cam - Tp[:, :3, 3])
    return out[0] if single else out


def summarize(points: Array, max_motion: float, timestamp: float = 0.0) -> DigitizedPoint:
    """Window mean and jitter of per-frame points (n, 3) [m]; refuses when a point lies
    more than ``max_motion`` [m] from the mean."""
    mean = points.mean(axis=0)
    dist = np.linalg.norm(points - mean, axis=1)
    worst = float(dist.max())
    if worst > max_motion:
        raise DigitizationError(
            "hold the digitizer still on the point",
            field="digitizer motion",
            value=f"{worst * 1e3:.3f} mm from the window mean (frame {int(dist.argmax())})",
            expected=f"≤ {max_motion * 1e3:.3f} mm",
        )
    return DigitizedPoint(mean, points, math.sqrt(float(np.mean(dist**2))), worst, timestamp)


def digitize(
    T_cam_patient: ArrayLike,
    T_cam_digitizer: ArrayLike,
    p_dtip: ArrayLike,
    max_motion: float = DEFAULT_MAX_MOTION,
) -> DigitizedPoint:
    """Digitize from (N, 4, 4) pose arrays of one window (all frames taken as ok)."""
    pts = tip_in_patient(T_cam_patient, T_cam_digitizer, p_dtip)
    return summarize(np.atleast_2d(pts), max_motion)


class Digitizer:
    """Accumulates per-frame marker poses and digitizes the tip point (eq. 2).

    Parameters
    ----------
    p_dtip: digitizer tip in its marker frame [m] (pivot calibration ``tip_offset``).
    window: number of most recent frames averaged.
    max_motion: largest accepted distance [m] of a frame's point from the window mean.
    accepted: marker statuses counted as ok (default ``OK`` only: every LED seen; add
        ``MarkerStatus.PARTIAL`` to accept poses with hidden LEDs).
    max_skew: largest accepted timestamp difference [s] between the two poses of a frame.
    """

    def __init__(
        self,
        p_dtip: ArrayLike,
        *,
        window: int = DEFAULT_WINDOW,
        max_motion: float = DEFAULT_MAX_MOTION,
        accepted: Iterable[MarkerStatus | str] = (MarkerStatus.OK,),
        max_skew: float = 1e-3,
    ) -> None:
        self.p_dtip = se3.as_array(p_dtip, (3,), "p_dtip")
        if int(window) < 1:
            raise InputError(field="window", value=window, expected="≥ 1 frame")
        if not max_motion > 0:
            raise InputError(field="max_motion", value=max_motion, expected="> 0 m")
        self.window = int(window)
        self.max_motion = float(max_motion)
        self.accepted = parse_statuses(accepted)
        self.max_skew = float(max_skew)
        self._frames: deque[tuple[MarkerPose, MarkerPose]] = deque(maxlen=self.window)

    def reset(self) -> None:
        """Forget all frames (e.g. after moving to the next fiducial)."""
        self._frames.clear()

    def add(self, patient: MarkerPose, digitizer: MarkerPose) -> None:
        """Add one frame: the patient and digitizer marker poses from the same camera frame."""
        for name, mp in (("patient", patient), ("digitizer", digitizer)):
            if not isinstance(mp, MarkerPose):
                raise InputError(field=name, value=type(mp).__name__, expected="a MarkerPose")
        self._frames.append((patient, digitizer))

    def add_matrices(
        self, T_cam_patient: ArrayLike, T_cam_digitizer: ArrayLike, timestamp: float = 0.0
    ) -> None:
        """Add one frame given as 4×4 poses [m] from another source (taken as ok)."""
        self.add(
            MarkerPose.from_matrix("patient", np.asarray(T_cam_patient, float), timestamp),
            MarkerPose.from_matrix("digitizer", np.asarray(T_cam_digitizer, float), timestamp),
        )

    @property
    def n_frames(self) -> int:
        return len(self._frames)

    @property
    def ready(self) -> bool:
        """True when the window is full."""
        return len(self._frames) == self.window

    def result(self) -> DigitizedPoint:
        """The digitized point over the current window.

        Raises :class:`DigitizationError` when the window is not full, a marker in it is not
        ok (status not accepted or no pose), the two poses of a frame are from different
        times, or the digitizer moved more than ``max_motion``.
        """
        if not self.ready:
            raise DigitizationError(
                field="window", value=f"{self.n_frames} frames", expected=f"{self.window} frames"
            )
        Tp, Td = [], []
        for k, (pat, dig) in enumerate(self._frames):
            for name, mp in (("patient", pat), ("digitizer", dig)):
                if mp.status not in self.accepted or not mp.has_pose:
                    raise DigitizationError(
                        field=f"{name} marker '{mp.name}' in window frame {k}",
                        value=mp.status.value,
                        expected=" or ".join(sorted(s.value for s in self.accepted)),
                    )
            skew = abs(pat.timestamp - dig.timestamp)
            if skew > self.max_skew:
                raise DigitizationError(
                    field=f"window frame {k} timestamps",
                    value=f"{skew * 1e3:.2f} ms apart",
                    expected=f"≤ {self.max_skew * 1e3:.2f} ms (poses of one camera frame)",
                )
            Tp.append(pat.T_cam_marker)
            Td.append(dig.T_cam_marker)
        pts = tip_in_patient(np.stack(Tp), np.stack(Td), self.p_dtip)
        return summarize(pts, self.max_motion, self._frames[-1][1].timestamp)
