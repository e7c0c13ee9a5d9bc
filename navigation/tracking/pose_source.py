"""Pose sources: anything that yields, frame after frame, the poses of the tracked markers.

The transform chain, guidance, the OpenIGTLink server, the recorder and the robot consume
poses, not images.  A :class:`PoseSource` hides where they come from (design sketch, "seams
for real hardware"):

- :class:`TrackerPoseSource` — this project's optical tracker (paper III.B: blobs → stereo
  triangulation → marker identification) run on any :class:`navigation.vision.frames.FrameSource`
  (the simulator, a recording, OpenCV cameras or video files);
- ``navigation.tracking.replay.RecordingPoseSource`` — the marker results stored in a recording,
  exactly as they were tracked;
- ``navigation.tracking.ndi_source.NDIPoseSource`` — an NDI Polaris/Vega/Aurora tracker.

Every source yields :class:`PoseFrame` objects: a timestamp [s], a sequence index and one
:class:`navigation.markers.pose.MarkerPose` per marker (with its status; a marker that is not
seen is reported ``missing``, never with a stale pose).
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, NamedTuple

from navigation.markers.pose import MarkerPose
from navigation.vision.source import Source

if TYPE_CHECKING:  # pragma: no cover - typing only
    from navigation.vision.frames import FrameSource, StereoFrame


class PoseFrame(NamedTuple):
    """The marker poses of one acquisition.

    Attributes
    ----------
    timestamp: acquisition time [s] (the source's clock).
    poses: marker name → :class:`MarkerPose` (every marker the source knows, found or not).
    index: sequence number of the acquisition in the source (0-based).
    frame: the stereo images the poses were computed from, when the source has them.
    extra: source-specific data (e.g. the tracker's triangulated points), or ``None``.
    """

    timestamp: float
    poses: Mapping[str, MarkerPose]
    index: int = 0
    frame: StereoFrame | None = None
    extra: Any = None


class PoseSource(Source[PoseFrame]):
    """A stream of :class:`PoseFrame` objects; ``read()`` returns ``None`` at the end.

    Usable as an iterator and as a context manager (``close()`` on exit).
    """

    @abc.abstractmethod
    def read(self) -> PoseFrame | None:
        """The next pose frame, or ``None`` when the source is exhausted."""


class TrackerPoseSource(PoseSource):
    """The optical tracker applied to every frame of a frame source.

    Parameters
    ----------
    frames: any :class:`navigation.vision.frames.FrameSource`.
    tracker: a ``navigation.tracking.tracker.Tracker`` (anything with ``process(frame)`` returning a
        result with ``timestamp`` and ``markers``: dict[str, MarkerPose]).
    keep_frames: attach the stereo frame to each :class:`PoseFrame` (for recording).

    The triangulated points of the tracking result (``result.points``) are passed on in
    :attr:`PoseFrame.extra`.
    """

    def __init__(self, frames: FrameSource, tracker: Any, keep_frames: bool = False) -> None:
        self.frames = frames
        self.tracker = tracker
        self.keep_frames = keep_frames
        self._count = 0
        self.last_result: Any = None

    def read(self) -> PoseFrame | None:
        frame = self.frames.read()
        if frame is None:
            return None
        result = self.tracker.process(frame)
        self.last_result = result
        index = int(getattr(frame, "index", self._count))
        self._count += 1
        return PoseFrame(
            timestamp=float(result.timestamp),
            poses=dict(result.markers),
            index=index,
            frame=frame if self.keep_frames else None,
            extra=getattr(result, "points", None),
        )

    def close(self) -> None:
        self.frames.close()


__all__ = ["PoseFrame", "PoseSource", "TrackerPoseSource"]
