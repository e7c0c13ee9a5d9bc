"""The optical tracker: one stereo frame in, every marker's pose out (paper Fig. 7).

Pipeline per :class:`~navigation.vision.frames.StereoFrame` (paper III.B.1 then III.B.2):

1. blobs in both images (threshold, dilation/erosion, labelling, sub-pixel centroid —
   :func:`navigation.vision.blobs.detect_blobs_pair`);
2. epipolar matching and triangulation (:func:`navigation.vision.stereo.match_and_triangulate`);
3. geometric identification of the known markers and pose by SVD
   (:class:`navigation.markers.identify.identifier.Identifier`, noise model from the rig);
4. (``refine_poses``, on by default) each stereo pose re-fitted with the rig's anisotropic
   triangulation noise — depth along the viewing ray is ~8× noisier than across it at
   0.6 m, and the SVD fit lets it leak into the rotation
   (:class:`navigation.tracking.pose_refine.PoseRefiner`, one batch per frame).

Once markers are tracked, the **tracking mode** (``windows``, on by default,
:mod:`navigation.tracking.windowed`) replaces steps 1–3 by a search in windows around each
marker's predicted LED images, with the refit from the prediction gated as the
identification's; a loss (a tracked marker not found in its windows) and every
``windows.full_every``-th frame go through the full pipeline above, which alone acquires
markers entering the view and sees the strays outside the windows (a marker found in its
windows whose spots then fail a test is missing in that frame, the others tracked).  The
markers the windows found keep their poses there: the full pipeline runs on the rest of
the frame's spots for the other markers only (``skip`` of the identification), so that a
frame with one marker lost does not pay the identification of all of them again.

Every pose is measured in its own frame: a :class:`~navigation.markers.pose.MarkerPose`
carries the frame's timestamp, and a marker not identified in this frame is
``missing``/``ambiguous`` — a stale pose is never reported as ``ok``.

Two safeguards and one memory:

* **Merged spots.**  A stray reflection overlapping an LED's spot in one image biases its
  centroid by up to a few pixels, hence the triangulated LED by millimetres *along the
  viewing ray* — which a rigid fit can absorb into a rotation when that LED is the only
  lever arm about some axis (the L's foot: a 6 mm depth error becomes an 18° turn about
  the column with a 0.05 mm RMS fit).  No 3D residual can see that, the image can: the
  merged spot is elongated while the same LED in the other image is round.  Points whose
  two spots differ in elongation by more than ``suspect_elongation_delta`` (or either
  exceeds ``suspect_elongation``) are *suspect*: they help recognise the marker but are
  left out of its pose (``partial``; ``ambiguous`` when the rest cannot fix a pose).
* **Exclusivity.**  Each marker appears at most once per frame: the identification's
  global choice (:mod:`navigation.markers.identify.identifier`) gives points and markers to one hypothesis
  each, so a view shared by two designs resolves once the other marker is found.
* **Continuity** (``continuity``, on by default).  The tracker remembers each marker's last
  pose and passes it, with its age, as a :class:`~navigation.markers.identify.identifier.PosePrior`: a
  hypothesis within the motion bound of the prior wins ties among hypotheses that all
  passed the gates (the pose is still fitted and verified on this frame's points only).
  A prior older than ``prior_max_age_s``, or a frame older than the prior (time ran
  backwards: a new sequence), drops it, and :meth:`Tracker.reset` forgets all of them; a
  marker lost longer than that is re-identified from an unambiguous view only.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from navigation.markers.geometry import MarkerGeometry, default_markers
from navigation.markers.identify.identifier import Identifier, IdentifyConfig, NoiseModel, PosePrior
from navigation.markers.identify.prior import consistent, prior_arrays
from navigation.markers.pose import MarkerPose
from navigation.tracking.frame_rest import Split, join, split_points
from navigation.tracking.pose_refine import PoseRefiner, RayNoise
from navigation.tracking.windowed import WindowConfig, WindowedFrame, WindowedTracking
from navigation.vision.blobs import BlobConfig, Blobs, detect_blobs_pair
from navigation.vision.camera import StereoRig
from navigation.vision.frames import StereoFrame
from navigation.vision.stereo import DEPTH_RANGE, StereoPoints, match_and_triangulate
from planning.errors import InputError, ShapeError


@dataclass(frozen=True)
class TrackerConfig:
    """Tolerances of the whole pipeline.

    blob: spot detection (:class:`~navigation.vision.blobs.BlobConfig`).
    epipolar_tol_px: largest row difference of a left/right pair in the rectified
        images [px].
    depth_range: plausible depths of a point ``(z_min, z_max)`` [m].
    continuity_rel: the stereo matcher's disparity-continuity unit
        (:func:`~navigation.vision.stereo.match_and_triangulate`): tighter than the matcher's
        generic 0.15, since a marker's LEDs lie within a few percent of their neighbours'
        depth (a 40 mm marker tilted 45° at 0.5 m: ≈ 6 %).  With two LEDs of a tilted
        marker on one image row, 0.15 let the centroid noise swap their matches in 2 of
        830 freehand frames (a ghost pair ±17 % in disparity, the marker lost); 0.08 none.
    centroid_noise_px: expected centroid noise [px]; with the rig it sets the
        identification's triangulation noise model.
    identify: identification tolerances; its ``noise`` is replaced by the rig's.
    recognizer: ``"geometric"`` (3-D distances, :mod:`navigation.markers.identify.identifier`) or ``"neural"``
        (the network on each camera's blobs, poses by SVD — :mod:`navigation.neural.identify`).
    monocular: give markers seen by one camera only a PnP pose, status ``monocular``
        (:mod:`navigation.neural.monocular`; needs torch).
    recognizer_weights: weights file of the network (``None``: the shipped one).
    suspect_elongation_delta: a point whose left and right spots differ in elongation
        (``sqrt(λ_max/λ_min)``, see :class:`~navigation.vision.blobs.Blobs`) by more than this is
        suspect (a spot merged with a stray reflection; see the module docstring).  Round
        LED spots differ by ≤ 0.03 in the simulator (99.9 %); merged spots by 0.05–1.7.
    suspect_elongation: a point with a spot more elongated than this is suspect.
    continuity: use each marker's last pose as a prior (see the module docstring).  The
        age comes from the frames' timestamps: frames that all carry the same timestamp
        keep their priors, so call :meth:`Tracker.reset` between unrelated frames.
    prior_max_age_s: a prior older than this [s] is dropped.
    refine_poses: re-fit every stereo pose by Gauss–Newton on the Mahalanobis distance
        of the rig's noise model at ``centroid_noise_px`` (:mod:`navigation.tracking.pose_refine`);
        statuses and the LEDs used are unchanged, ``rms`` is the refined fit's.
    refine_iterations: Gauss–Newton steps from the SVD pose: on the tracking benchmark one
        step leaves the rotation 0.0008° RMS from the converged fit (2 % of its error),
        two 0.00003°; each step costs ≈ 3 % of the frame time.
    led_tolerance: per-axis σ [m] of the markers' LEDs as built against their design (the
        maker's tolerance; 0 = exact markers): the refit's noise model adds it to every
        LED (:class:`~navigation.tracking.pose_refine.RayNoise`), so that a manufacturing
        offset does not tilt the pose.
    windows: the tracking mode (:class:`~navigation.tracking.windowed.WindowConfig`, on by
        default): once markers are tracked, only windows around their predicted LED
        images are searched, with the full-frame search on a loss and every
        ``windows.full_every`` frames.  Needs ``continuity`` and the geometric recognizer
        without ``monocular``, and ``refine_poses`` (otherwise every frame is searched in
        full).
    """

    blob: BlobConfig = field(default_factory=BlobConfig)
    epipolar_tol_px: float = 1.5
    depth_range: tuple[float, float] = DEPTH_RANGE
    continuity_rel: float = 0.08
    centroid_noise_px: float = 0.1
    led_tolerance: float = 0.0
    identify: IdentifyConfig = field(default_factory=IdentifyConfig)
    recognizer: str = "geometric"
    monocular: bool = False
    recognizer_weights: str | None = None
    suspect_elongation_delta: float = 0.05
    suspect_elongation: float = 1.6
    continuity: bool = True
    prior_max_age_s: float = 0.5
    refine_poses: bool = True
    refine_iterations: int = 2
    windows: WindowConfig = field(default_factory=WindowConfig)

    def __post_init__(self) -> None:
        if self.recognizer not in ("geometric", "neural"):
            raise InputError(
                field="TrackerConfig.recognizer",
                value=self.recognizer,
                expected="'geometric' or 'neural'",
            )
        if not (np.isfinite(self.epipolar_tol_px) and self.epipolar_tol_px > 0):
            raise InputError(
                field="TrackerConfig.epipolar_tol_px",
                value=self.epipolar_tol_px,
                expected="a positive tolerance [px]",
            )
        if not (np.isfinite(self.continuity_rel) and 0 < self.continuity_rel <= 1):
            raise InputError(
                field="TrackerConfig.continuity_rel",
                value=self.continuity_rel,
                expected="a relative disparity change in (0, 1]",
            )
        if not (np.isfinite(self.centroid_noise_px) and self.centroid_noise_px > 0):
            raise InputError(
                field="TrackerConfig.centroid_noise_px",
                value=self.centroid_noise_px,
                expected="a positive noise level [px]",
            )
        if not (self.suspect_elongation_delta > 0):
            raise InputError(
                field="TrackerConfig.suspect_elongation_delta",
                value=self.suspect_elongation_delta,
                expected="> 0 (math.inf to disable)",
            )
        if not (self.suspect_elongation >= 1.0):
            raise InputError(
                field="TrackerConfig.suspect_elongation",
                value=self.suspect_elongation,
                expected="≥ 1 (math.inf to disable)",
            )
        if not (np.isfinite(self.prior_max_age_s) and self.prior_max_age_s >= 0):
            raise InputError(
                field="TrackerConfig.prior_max_age_s",
                value=self.prior_max_age_s,
                expected="a finite age ≥ 0 [s]",
            )
        if not (isinstance(self.refine_iterations, int) and self.refine_iterations >= 1):
            raise InputError(
                field="TrackerConfig.refine_iterations",
                value=self.refine_iterations,
                expected="an integer ≥ 1",
            )
        if not isinstance(self.windows, WindowConfig):
            raise InputError(
                field="TrackerConfig.windows",
                value=type(self.windows).__name__,
                expected="a WindowConfig",
            )


class TrackingResult(NamedTuple):
    """All markers of one frame.

    timestamp: the frame's acquisition time [s].
    markers: name → :class:`MarkerPose` for every known marker (order of the marker list).
    points: the triangulated points [m, in ``cam``] the markers were identified among.
    point_index: name → indices into ``points`` of the LEDs in ``leds_used``.
    blobs: the (left, right) blobs the points came from.
    windows: ``None`` for a full-frame search; for a frame tracked in windows
        (:mod:`navigation.tracking.windowed`) the (left, right) windows (n, 4)
        ``[x0, y0, x1, y1)`` [px] searched — then ``blobs`` and ``points`` are only those
        inside the windows (the tracked markers' LEDs), strays elsewhere are not seen.
    """

    timestamp: float
    markers: dict[str, MarkerPose]
    points: StereoPoints
    point_index: dict[str, tuple[int, ...]] | None = None
    blobs: tuple[Blobs, Blobs] | None = None
    windows: tuple[np.ndarray, np.ndarray] | None = None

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
        self.refiner = PoseRefiner(
            self.markers,
            RayNoise(rig, self.config.centroid_noise_px, tolerance=self.config.led_tolerance),
            self.config.refine_iterations,
        )
        # --- neural recognizer hook (navigation.neural; torch is imported only when used) ---
        self.neural = None
        if self.config.recognizer == "neural" or self.config.monocular:
            from navigation.neural.recognizer import NeuralRecognizer

            self.neural = NeuralRecognizer.load(self.config.recognizer_weights)
            self.neural.check_markers(self.markers)
        # --- end of hook ---
        self.image_shape = (rig.left.image_size[1], rig.left.image_size[0])  # (H, W)
        self._last: dict[str, tuple[np.ndarray, float]] = {}  # name → (T_cam_marker, t)
        self._prev: dict[str, tuple[np.ndarray, float]] = {}  # the pose before, for velocity
        self._names = [m.name for m in self.markers]
        cfg = self.config
        self.windowed: WindowedTracking | None = None
        if cfg.windows.enabled and cfg.continuity and cfg.refine_poses and self.neural is None:
            self.windowed = WindowedTracking(
                rig,
                self.markers,
                self.identifier.tables.marker_tables,
                self.identify_config,
                cfg.windows,
                cfg.blob,
                cfg.epipolar_tol_px,
                cfg.depth_range,
                self.refiner.noise,
                cfg.refine_iterations,
            )

    def reset(self) -> None:
        """Forget the markers' last poses (start of a new, unrelated sequence)."""
        self._last.clear()
        self._prev.clear()
        if self.windowed is not None:
            self.windowed.full_done()

    def _remember(self, poses: dict[str, MarkerPose], t: float, bounded: bool = False) -> None:
        """Each posed marker's pose becomes its last one, the one before kept for velocity
        when the new pose continues it (within the identification's motion bound of it,
        :mod:`navigation.markers.identify.prior`): a pose beyond that bound is a
        re-acquisition after a jump — the marker lost and found elsewhere, or a new
        sequence within ``prior_max_age_s`` — whose velocity is unknown (a constant-velocity
        prediction from the two would throw the windows off by the whole jump again).
        ``bounded``: the poses passed that bound already (the windows' gates)."""
        if not self.config.continuity:
            return
        for name, mp in poses.items():
            if mp.has_pose:
                before = self._last.get(name)
                if before is not None and (bounded or self._continues(before, mp.T_cam_marker, t)):
                    self._prev[name] = before
                else:
                    self._prev.pop(name, None)
                self._last[name] = (mp.T_cam_marker, t)

    def _continues(self, before: tuple[np.ndarray, float], T: np.ndarray, t: float) -> bool:
        """Whether the pose ``T`` at ``t`` [s] lies within the motion bound of the pose
        ``before`` = (pose, time) (the prior's, :func:`navigation.markers.identify.prior.consistent`)."""
        T0, t0 = before
        age = t - t0
        if not age >= 0.0:
            return False
        pri = prior_arrays({0: PosePrior(T0, age)}, 1, self.identify_config)
        return bool(consistent(pri, np.zeros(1, dtype=np.intp), T[None, :3, :3], T[None, :3, 3])[0])

    def priors(self, timestamp: float) -> dict[str, PosePrior]:
        """The priors a frame at ``timestamp`` [s] uses (see the module docstring); drops
        the expired ones."""
        if not self.config.continuity:
            return {}
        out = {}
        for name, (T, t) in list(self._last.items()):
            age = timestamp - t
            if 0.0 <= age <= self.config.prior_max_age_s:
                out[name] = PosePrior(T, age)
            else:
                del self._last[name]
        return out

    def _expire(self, timestamp: float) -> None:
        """Drop the priors a frame at ``timestamp`` [s] would not use (:meth:`priors`)."""
        limit = self.config.prior_max_age_s
        for name, (_, t) in list(self._last.items()):
            if not (0.0 <= timestamp - t <= limit):
                del self._last[name]

    def suspect_points(self, left: Blobs, right: Blobs, points: StereoPoints) -> np.ndarray:
        """(K,) bools: points whose two spots differ in shape (a merged stray reflection)."""
        cfg = self.config
        el = left.elongation[points.left_index]
        er = right.elongation[points.right_index]
        return (np.abs(el - er) > cfg.suspect_elongation_delta) | (
            np.maximum(el, er) > cfg.suspect_elongation
        )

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
        t = frame.timestamp
        wt = self.windowed
        out = None
        if wt is not None and self._last:
            self._expire(t)
            hj = wt.tracked(self._last, t)
            if hj:
                due = wt.due_full()
                out = wt.track(frame, hj, self._last, self._prev, self.suspect_points)
                if out is not None and not out.lost and not due:
                    poses = dict(zip(self._names, out.poses))  # refitted already
                    index = dict(zip(self._names, out.point_index))
                    self._remember(poses, t, bounded=True)
                    return TrackingResult(t, poses, out.points, index, out.blobs, out.windows)
            # a loss, the periodic search or nothing tracked: the full frame (for the
            # markers the windows did not find, when they found some)
        if wt is not None:
            wt.full_done()
        left, right, points = self._full_points(frame)
        if out is not None and any(mp.has_pose for mp in out.poses):
            split = split_points(left, right, points, out)
            if (split.spot_left >= 0).all() and (split.spot_right >= 0).all():
                return self._rest_of_frame(frame, out, (left, right, points), split)
            # a windowed LED's spot not among the full frame's (e.g. cut by a window's
            # edge): its full-frame point could be claimed again, so the plain full path
        names = self._names
        # --- neural recognizer hook ---
        if self.neural is not None:
            return self._process_neural(frame, left, right, points, names)
        # --- end of hook ---
        suspect = self.suspect_points(left, right, points) if points.count else None
        prior = self.priors(t) if self._last else None
        ident = self.identifier.run(points.points, t, suspect=suspect, prior=prior)
        poses = dict(zip(names, ident.poses))
        index = dict(zip(names, ident.point_index))
        poses = self._refine(poses, index, points)
        self._remember(poses, t)
        return TrackingResult(frame.timestamp, poses, points, index, (left, right))

    def _full_points(self, frame: StereoFrame) -> tuple[Blobs, Blobs, StereoPoints]:
        """The full frame's spots (left, right) and their triangulated points."""
        cfg = self.config
        left, right = detect_blobs_pair(frame.left, frame.right, cfg.blob)
        points = match_and_triangulate(
            self.rig,
            left,
            right,
            cfg.epipolar_tol_px,
            depth_range=cfg.depth_range,
            continuity_rel=cfg.continuity_rel,
        )
        return left, right, points

    def _rest_of_frame(
        self,
        frame: StereoFrame,
        out: WindowedFrame,
        full: tuple[Blobs, Blobs, StereoPoints],
        split: Split,
    ) -> TrackingResult:
        """The full-frame search for the markers the windows did not find (lost, failed,
        not tracked), the periodic one included (:mod:`navigation.tracking.frame_rest`):
        the full path's spots and points (``full``) less the LEDs of the markers found in
        ``out`` (``split``, every one of their spots found in the full frame), identified
        among the other markers only and refitted as in the full path; the markers found
        keep their windowed poses (the full path's, module docstring)."""
        t = frame.timestamp
        left, right, _ = full
        rest, names = split.rest, self._names
        new: dict[str, MarkerPose] = {}
        new_index: dict[str, tuple[int, ...]] = {}
        if rest.count:
            posed = {names[j] for j in split.found}
            prior = {n: p for n, p in self.priors(t).items() if n not in posed}
            suspect = self.suspect_points(left, right, rest)
            ident = self.identifier.run(
                rest.points, t, suspect=suspect, prior=prior, skip=split.found
            )
            new = dict(zip(names, ident.poses))
            new_index = dict(zip(names, ident.point_index))
            new = self._refine(new, new_index, rest)
        poses, index, points = join(names, out, split, new, new_index)
        self._remember(poses, t)
        return TrackingResult(t, poses, points, index, (left, right))

    def _refine(
        self, poses: dict[str, MarkerPose], index: dict[str, tuple[int, ...]], points: StereoPoints
    ) -> dict[str, MarkerPose]:
        """``poses`` with the stereo ones re-fitted (``refine_poses``; module docstring)."""
        if not self.config.refine_poses or not any(mp.has_pose for mp in poses.values()):
            return poses
        return self.refiner(poses, index, points.points)

    # --- neural recognizer hook ---
    def _process_neural(self, frame, left, right, points, names) -> TrackingResult:
        """``recognizer="neural"`` and/or the ``monocular`` fallback (navigation.neural)."""
        from navigation.neural.identify import NeuralIdentifyConfig, identify_neural
        from navigation.neural.monocular import monocular_fallback

        cfg, t = self.config, frame.timestamp
        if cfg.recognizer == "neural":
            ncfg = NeuralIdentifyConfig(monocular=cfg.monocular)
            res = identify_neural(
                self.neural, self.rig, left.centroids, right.centroids, points, t, ncfg, names
            )
            poses, index = res.poses, res.point_index
        else:
            ident = self.identifier.run(points.points, t)
            poses = dict(zip(names, ident.poses))
            index = dict(zip(names, ident.point_index))
            mono = monocular_fallback(
                self.neural, self.rig, left.centroids, right.centroids, poses, t, names=names
            )
            for name, est in mono.items():
                if not poses[name].has_pose:
                    poses[name] = est.pose
        index = {n: tuple(index.get(n, ())) for n in names}
        poses = self._refine({n: poses[n] for n in names}, index, points)  # not monocular
        return TrackingResult(t, poses, points, index, (left, right))

    # --- end of hook ---


__all__ = ["Tracker", "TrackerConfig", "TrackingResult"]
