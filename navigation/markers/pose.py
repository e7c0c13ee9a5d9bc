"""The tracker's per-marker result, shared by everything downstream of tracking.

Calibration, digitization, the transform chain and the robot consume
:class:`MarkerPose` objects, whether they come from this tracker, a replay or
another tracker (NDI...).  A pose is usable only when ``status`` is
:attr:`MarkerStatus.OK` (or ``PARTIAL``: identified with hidden LEDs) and it is
fresh; a missing or ambiguous marker never carries a pose.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from planning.errors import InputError
from planning.se3 import Array


class MarkerStatus(str, enum.Enum):
    """Outcome of identifying one marker in one frame."""

    OK = "ok"  #: every LED identified; pose from all of them
    PARTIAL = "partial"  #: identified with 1–2 LEDs hidden (≥ 3 used)
    MONOCULAR = "monocular"  #: seen by one camera only; pose by PnP, worse depth accuracy
    AMBIGUOUS = "ambiguous"  #: two or more interpretations fit equally well; no pose
    MISSING = "missing"  #: not found in this frame; no pose

    @property
    def has_pose(self) -> bool:
        """True when a pose is reported (ok, partial or monocular)."""
        return self in (MarkerStatus.OK, MarkerStatus.PARTIAL, MarkerStatus.MONOCULAR)


def parse_statuses(
    accepted: Iterable[MarkerStatus | str], field: str = "accepted"
) -> frozenset[MarkerStatus]:
    """The set of statuses named by ``accepted`` (enum members or their values).

    Raises :class:`InputError` naming ``field`` on an unknown status.
    """
    try:
        return frozenset(MarkerStatus(s) for s in accepted)
    except ValueError:
        raise InputError(
            field=field,
            value=list(accepted),
            expected=" / ".join(m.value for m in MarkerStatus),
        ) from None


@dataclass(frozen=True)
class MarkerPose:
    """One marker in one frame.

    Attributes
    ----------
    name: marker name (``"T"``, ``"L"``, ``"Seven"`` or a custom one).
    status: see :class:`MarkerStatus`.
    T_cam_marker: pose of the marker in ``cam`` [m], or ``None`` without a pose.
    rms: RMS distance [m] between the measured LED points and the fitted model.
    leds_used: indices (into the marker's LED list) of the LEDs used for the pose.
    timestamp: acquisition time of the frame [s].
    """

    name: str
    status: MarkerStatus
    T_cam_marker: Array | None = None
    rms: float = float("nan")
    leds_used: tuple[int, ...] = field(default_factory=tuple)
    timestamp: float = 0.0

    @property
    def has_pose(self) -> bool:
        return self.status.has_pose and self.T_cam_marker is not None

    def is_fresh(self, now: float, max_age: float) -> bool:
        """True when this pose exists and is at most ``max_age`` [s] old at time ``now`` [s]."""
        return self.has_pose and (now - self.timestamp) <= max_age

    @staticmethod
    def missing(name: str, timestamp: float = 0.0) -> MarkerPose:
        return MarkerPose(name, MarkerStatus.MISSING, None, float("nan"), (), timestamp)

    @staticmethod
    def from_matrix(name: str, T_cam_marker: Array, timestamp: float = 0.0) -> MarkerPose:
        """A pose from another source (a file, a replay, another tracker): status ok."""
        return MarkerPose(
            name, MarkerStatus.OK, np.asarray(T_cam_marker, float), 0.0, (), timestamp
        )
