"""Where the closed loop's tracked frames come from: the :class:`PoseFeed` seam.

A feed delivers :class:`TrackedFrame` objects — one camera frame's marker poses by role, its
exposure time and the arm's joints at the exposure — to the control loop, which polls it every
tick (:class:`robot.tracked_axis.TrackedAxis`).  Implementations: the simulated camera in the
loop (:mod:`robot.sim.camera`), a tracker thread on a real camera.  A pose is *usable*
(:func:`usable`) when its status is one of :data:`USABLE` and it has a pose.  Units: m, rad, s.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from typing import NamedTuple

from navigation.markers.pose import MarkerPose, MarkerStatus
from planning.se3 import Array

#: Marker statuses whose pose the chain uses.
USABLE = frozenset({MarkerStatus.OK, MarkerStatus.PARTIAL})


def usable(pose: MarkerPose | None) -> bool:
    """Whether ``pose`` (``None``: the marker is not in the frame) has a pose the chain uses:
    a status in :data:`USABLE` and a ``T_cam_marker``."""
    return pose is not None and pose.status in USABLE and pose.T_cam_marker is not None


class TrackedFrame(NamedTuple):
    """One tracked camera frame: exposure ``timestamp`` [s], the marker poses by role, and the
    arm's joints [rad] at the exposure."""

    timestamp: float
    poses: Mapping[str, MarkerPose]
    q: Array


class PoseFeed(abc.ABC):
    """A source of tracked frames, polled by the control loop every tick."""

    @abc.abstractmethod
    def poll(self, t: float, q: Array) -> list[TrackedFrame]:
        """Frames that became available by time ``t`` [s] (the arm is at ``q`` now)."""

    @property
    @abc.abstractmethod
    def period(self) -> float:
        """Nominal frame period [s]."""


__all__ = ["USABLE", "PoseFeed", "TrackedFrame", "usable"]
