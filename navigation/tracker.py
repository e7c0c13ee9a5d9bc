"""The optical tracker: one stereo frame in, every marker's pose out (paper Fig. 7).

Pipeline per :class:`~navigation.frames.StereoFrame` (paper III.B.1 then III.B.2):

1. blobs in both images (threshold, dilation/erosion, labelling, sub-pixel centroid —
   :func:`navigation.blobs.detect_blobs_pair`);
2. epipolar matching and triangulation (:func:`navigation.stereo.match_and_triangulate`);
3. geometric identification of the known markers and pose by SVD
   (:class:`navigation.identify.Identifier`, noise model from the rig).

Every frame is processed from scratch: a :class:`~navigation.marker_pose.MarkerPose`
carries the frame's timestamp, and a marker not identified in this frame is
``missing``/``ambiguous`` — a stale pose is never reported as ``ok``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from navigation.blobs import BlobConfig, Blobs, detect_blobs_pair
from navigation.camera import StereoRig
from navigation.frames import StereoFrame
from navigation.identify import Identifier, IdentifyConfig, NoiseModel
from navigation.marker_pose import MarkerPose
from navigation.markers import MarkerGeometry, default_markers
from navigation.stereo import DEPTH_RANGE, StereoPoints, match_and_triangulate
from planning.errors import InputError, ShapeError


@dataclass(frozen=True)
class TrackerConfig:
    """Tolerances of the whole pipeline.

    blob: spot detection (:class:`~navigation.blobs.BlobConfig`).
    epipolar_tol_px: largest row difference of a left/right pair in the rectified
        images [px].
    depth_range: plausible depths of a point ``(z_min, z_max)`` [m].
    centroid_noise_px: expected centroid noise [px]; with the rig it sets the
        identification's triangulation noise model.
    identify: identification tolerances; its ``noise`` is replaced by the rig's.
    """

    blob: BlobConfig = field(default_factory=BlobConfig)
    epipolar_tol_px: float = 1.5
    depth_range: tuple[float, float] = DEPTH_RANGE
    centroid_noise_px: float = 0.1
    identify: IdentifyConfig = field(default_factory=IdentifyConfig)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.epipolar_tol_px) and self.epipolar_tol_px > 0):
            raise InputError(
                field="TrackerConfig.epipolar_tol_px",
                value=self.epipolar_tol_px,
                expected="a positive tolerance [px]",
            )
        if not (np.isfinite(self.centroid_noise_px) and self.centroid_noise_px > 0):
            raise InputError(
                field="TrackerConfig.centroid_noise_px",
                value=self.centroid_noise_px,
                expected="a positive noise level [px]",
            )


class TrackingResult(NamedTuple):
    """All markers of one frame.

    timestamp: the frame's acquisition time [s].
    markers: name → :class:`MarkerPose` for every known marker (order of the marker list).
    points: the triangulated points [m, in ``cam``] the markers were identified among.
    point_index: name → indices into ``points`` of the LEDs in ``leds_used``.
    blobs: the (left, right) blobs the points came from.
    """

    timestamp: float
    markers: dict[str, MarkerPose]
    points: StereoPoints
    point_index: dict[str, tuple[int, ...]] | None = None
    blobs: tuple[Blobs, Blobs] | None = None

    def unassigned_points(self) -> np.ndarray:
        """Indices of the points no marker used (stray reflections, hidden markers)."""
        used = {i for idx in (self.point_index or {}).values() for i in idx}
        return np.array([i for i in range(self.points.count) if i not in used], dtype=np.intp)


class Tracker:
    """Stereo frames → identified marker poses, for one rig and one marker set."""

    def __init__(
        self,
        rig: StereoRig,
        markers: Sequence[MarkerGeometry] | None = None,
        config: TrackerConfig | None = None,
    ) -> None:
        if not isinstance(rig, StereoRig):
            raise InputError(field="rig", value=type(rig).__name__, expected="a StereoRig")
        self.rig = rig
        self.markers = list(default_markers() if markers is None else markers)
        for i, m in enumerate(self.markers):
            if not isinstance(m, MarkerGeometry):
                raise InputError(
                    field=f"markers[{i}]", value=type(m).__name__, expected="a MarkerGeometry"
                )
        self.config = config or TrackerConfig()
        noise = NoiseModel.from_rig(rig, self.config.centroid_noise_px)
        self.identify_config = dataclasses.replace(self.config.identify, noise=noise)
        self.identifier = Identifier(self.markers, self.identify_config)
        self.image_shape = (rig.left.image_size[1], rig.left.image_size[0])  # (H, W)

    def process(self, frame: StereoFrame) -> TrackingResult:
        """Track one frame.  Raises :class:`ShapeError` when the images do not have the
        rig's image size; a frame without markers is a normal result (all ``missing``)."""
        if not isinstance(frame, StereoFrame):
            raise InputError(field="frame", value=type(frame).__name__, expected="a StereoFrame")
        if frame.left.shape != self.image_shape:
            raise ShapeError(
                field="frame.left",
                value=f"shape {frame.left.shape}",
                expected=f"the rig's image size (H, W) = {self.image_shape}",
            )
        cfg = self.config
        left, right = detect_blobs_pair(frame.left, frame.right, cfg.blob)
        points = match_and_triangulate(
            self.rig, left, right, cfg.epipolar_tol_px, depth_range=cfg.depth_range
        )
        ident = self.identifier.run(points.points, frame.timestamp)
        names = [m.name for m in self.markers]
        return TrackingResult(
            frame.timestamp,
            dict(zip(names, ident.poses)),
            points,
            dict(zip(names, ident.point_index)),
            (left, right),
        )


__all__ = ["Tracker", "TrackerConfig", "TrackingResult"]
