"""Stereo identification with the neural recognizer (``recognizer="neural"``).

The network is the paper's alternative (III.B.2.b) to the geometric "physical method"
(:mod:`navigation.markers.identify.identifier`): it identifies the markers in the 2-D blobs of each camera and
labels every blob with its LED.  The labelled blobs carry over to the triangulated points
through the stereo match (``StereoPoints.left_index`` / ``right_index``), and the pose is the
exact SVD fit (Arun/Umeyama, :func:`navigation.markers.rigid.rigid_fit`) on those LED↔point pairs
(best assignment by :mod:`navigation.neural.refine`), followed by one re-association of every
LED to its nearest unused point and a refit when that changes the pairs.  So the
network decides *which* marker and *which* LED; the accuracy of the pose is the triangulation's,
as for the geometric method.  A marker the network finds in one camera only, or whose blobs were
not matched in stereo, gets a monocular PnP pose (:mod:`navigation.neural.monocular`) if
``config.monocular``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from navigation.markers.pose import MarkerPose, MarkerStatus
from navigation.markers.rigid import rigid_fit
from navigation.neural.features import MIN_POINTS
from navigation.neural.framecache import FrameCache
from navigation.neural.monocular import MonocularConfig, MonocularEstimate, monocular_poses
from navigation.neural.recognizer import Candidate
from navigation.neural.refine import MAX_ASSIGNMENTS as MAX_ASSIGNMENTS  # re-exported
from navigation.neural.refine import collinear, refine
from navigation.neural.refine import refine_labels as refine_labels  # re-exported
from planning.errors import GeometryError, InputError
from planning.se3 import Array, as_array


@dataclass(frozen=True)
class NeuralIdentifyConfig:
    """Gates of the stereo fit (SI units) and the monocular fallback switch."""

    max_rms: float = 2.0e-3  #: cap on the RMS LED residual of the SVD fit [m]
    min_rms_gate: float = 0.4e-3  #: floor of the RMS gate [m]
    rms_sigmas: float = 2.0  #: RMS gate in σ of the stereo depth noise at the marker's depth
    centroid_noise_px: float = 0.1  #: centroid noise of the noise model [px]
    reassociate_tol: float = 3.0e-3  #: LED ↔ point re-association radius after the fit [m]
    min_facing_cos: float = 0.0  #: LEDs must face the camera: n·(−p̂) > this
    min_spread: float = 2.0e-3  #: LEDs within this of a line give no pose [m]
    min_leds: int = 4  #: fewest LEDs of a stereo pose (3-LED fits check too little)
    min_class_prob: float = 0.02  #: network readings at least this probable are verified
    max_drop: int = 3  #: blobs (strays) a proposal may leave out of its cluster
    monocular: bool = True  #: PnP pose for markers without enough triangulated LEDs
    monocular_config: MonocularConfig = field(default_factory=MonocularConfig)

    def __post_init__(self) -> None:
        for name in ("max_rms", "min_rms_gate", "rms_sigmas", "reassociate_tol", "min_spread"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InputError(field=f"NeuralIdentifyConfig.{name}", value=v, expected="> 0 [m]")


class NeuralIdentification(NamedTuple):
    """Result of :func:`identify_neural`: ``poses`` one :class:`MarkerPose` per marker of the
    network (missing when not found); ``candidates`` the network answer behind each found
    marker; ``camera`` which camera's blobs it came from (``"left"``/``"right"``);
    ``monocular`` the PnP estimates of markers posed from one camera; ``point_index`` the
    indices into ``points`` used for each stereo pose (in the order of ``leds_used``)."""

    poses: dict[str, MarkerPose]
    candidates: dict[str, Candidate]
    camera: dict[str, str]
    monocular: dict[str, MonocularEstimate]
    point_index: dict[str, tuple[int, ...]]


def _pairs(cand: Candidate, index_of_blob: dict[int, int]) -> tuple[Array, Array]:
    """(LED indices, point indices) of the candidate's labelled blobs that were triangulated."""
    leds, pts = [], []
    for blob, led in zip(cand.indices.tolist(), cand.leds.tolist()):
        if led >= 0 and blob in index_of_blob:
            leds.append(led)
            pts.append(index_of_blob[blob])
    return np.asarray(leds, dtype=int), np.asarray(pts, dtype=int)


def _verify(
    recognizer, cand: Candidate, index_of_blob, P: Array, taken, config, depth_noise, memo=None
):
    """The SVD check of one proposal on the points not yet taken (``None``: it fails).

    ``memo``: a dict of one frame (fixed ``P``, ``config``, ``depth_noise``); the check is a
    pure function of the marker, its LED↔point pairs and the taken points, so a proposal of the
    other camera (or of another drop level) with the same pairs reuses the answer."""
    leds, pts = _pairs(cand, index_of_blob)
    keep = np.array([p not in taken for p in pts], dtype=bool)
    if keep.sum() < MIN_POINTS:
        return None
    key = (cand.name, tuple(leds[keep].tolist()), tuple(pts[keep].tolist()), frozenset(taken))
    if memo is not None and key in memo:
        return memo[key]
    marker = recognizer.marker(cand.name)
    res = fit_stereo(marker, P, leds[keep], pts[keep], taken, config, depth_noise)
    if memo is not None:
        memo[key] = res
    return res


#: Fewest blobs of a proposal, and the stray allowance of the cluster split: the defaults
#: ``min_leds`` and ``max_drop`` of ``NeuralRecognizer.proposals``, which this module uses.
MIN_LEDS_PROPOSED = 4
SPLIT_MAX_DROP = 3


def fit_stereo(
    marker,
    points: Array,
    leds: Array,
    pts: Array,
    taken: set[int],
    config: NeuralIdentifyConfig,
    depth_noise: float | None = None,
) -> tuple[Array, float, Array, Array] | None:
    """SVD pose of ``marker`` from LED↔point pairs, re-associated once; ``None`` if it fails the
    gates.  When all pairs fail, each single pair is left out in turn (one wrong LED label from
    the network).  Returns (T_cam_marker, rms [m], LED indices, point indices)."""
    res = _fit_once(marker, points, leds, pts, taken, config, depth_noise)
    if res is None and len(leds) > config.min_leds:
        for k in range(len(leds)):
            keep = np.arange(len(leds)) != k
            res = _fit_once(marker, points, leds[keep], pts[keep], taken, config, depth_noise)
            if res is not None:
                break
    return res


def rms_gate(config: NeuralIdentifyConfig, pts: Array, depth_noise: float | None) -> float:
    """RMS gate [m] of a fit at the depth of ``pts``: ``rms_sigmas`` × the stereo depth noise
    ``Z² σ_px √2 / (f B)`` (``depth_noise`` = ``σ_px √2 / (f B)`` [1/m]), within
    [``min_rms_gate``, ``max_rms``]; ``max_rms`` without a noise model."""
    if depth_noise is None:
        return config.max_rms
    z = float(np.mean(pts[:, 2]))
    gate = config.rms_sigmas * z * z * depth_noise  # clipped as np.clip does
    return float(min(max(gate, config.min_rms_gate), config.max_rms))


def _fit_once(
    marker,
    points: Array,
    leds: Array,
    pts: Array,
    taken: set[int],
    config: NeuralIdentifyConfig,
    depth_noise: float | None = None,
) -> tuple[Array, float, Array, Array] | None:
    model = np.asarray(marker.leds, dtype=np.float64)
    if len(leds) < config.min_leds:
        return None
    leds, T, rms = refine(model, points[pts], leds, marker.normal)
    if T is None:
        try:
            fit = rigid_fit(points[pts], model[leds])
        except GeometryError:
            return None
        T, rms = fit.T_a_b, fit.rms
    elif collinear(model[leds]):
        return None  # as rigid_fit would refuse these LEDs
    # re-associate every LED to its nearest free point (catches blobs the network left out);
    # the refinement's fit of these pairs (the same least squares as rigid_fit) is kept when
    # the pairs do not change
    pred = model @ T[:3, :3].T + T[:3, 3]
    free = np.array([i for i in range(len(points)) if i not in taken], dtype=int)
    if len(free):
        diff = pred[:, None] - points[free][None]
        d = np.sqrt((diff * diff).sum(2))
        nearest = d.argmin(1)  # per LED: its nearest free point, at distance d_near
        d_near = d[np.arange(len(d)), nearest]
        free_list, tol = free.tolist(), config.reassociate_tol
        new_leds, new_pts, used = [], [], set()
        near_j, near_d = nearest.tolist(), d_near.tolist()
        for k in np.argsort(d.min(1)).tolist():
            j = near_j[k]
            if near_d[k] <= tol and free_list[j] not in used:
                new_leds.append(k)
                new_pts.append(free_list[j])
                used.add(free_list[j])
        same = sorted(zip(new_leds, new_pts)) == sorted(zip(leds.tolist(), pts.tolist()))
        if len(new_leds) >= config.min_leds and not same:
            leds, pts = np.asarray(new_leds), np.asarray(new_pts)
            try:
                fit = rigid_fit(points[pts], model[leds])
            except GeometryError:
                return None
            T, rms = fit.T_a_b, fit.rms
    sub = model[leds] - model[leds].mean(0)
    if np.linalg.svd(sub, compute_uv=False)[1] / np.sqrt(len(leds)) < config.min_spread / 2:
        return None
    if rms > rms_gate(config, points[pts], depth_noise):
        return None
    if marker.normal is not None:
        n_cam = T[:3, :3] @ np.asarray(marker.normal, dtype=np.float64)
        p = points[pts]
        if (-(p @ n_cam) / np.linalg.norm(p, axis=1) <= config.min_facing_cos).any():
            return None
    order = np.argsort(leds)
    return T, float(rms), leds[order], pts[order]


def identify_neural(
    recognizer,
    rig,
    left_px: ArrayLike,
    right_px: ArrayLike,
    points,
    timestamp: float = 0.0,
    config: NeuralIdentifyConfig | None = None,
    names: Sequence[str] | None = None,
) -> NeuralIdentification:
    """Identify the network's markers in one stereo frame.

    ``left_px``/``right_px``: the blob centroids (N, 2)/(M, 2) [px] of the two images;
    ``points``: their :class:`~navigation.vision.stereo.StereoPoints`; ``names``: restrict to these
    markers.  The left camera's blobs are read first, the right camera's (those whose points no
    pose used) only when markers are still missing.  The recognizer's proposals (cluster
    subsets read as each marker of probability ≥ ``config.min_class_prob``,
    :meth:`~navigation.neural.recognizer.NeuralRecognizer.proposals`) are verified by the SVD
    fit (residual gate, facing) in order of probability, a point serving one marker only — so
    where the 2-D views of two markers are alike (a strongly tilted 4-LED view) or a stray
    sits in the cluster, the 3-D geometry decides.  Markers still missing then get a monocular
    pose if ``config.monocular``.

    Cost: one :class:`~navigation.neural.framecache.FrameCache` serves the frame — the whole
    clusters of both images go through the network in one call, a blob subset is never
    evaluated twice (re-clustering after a pose, the right image's search, the monocular
    fallback reuse the readings), an SVD check with the same LED↔point pairs and taken points
    is not repeated, and drop levels no cluster is large enough for are skipped.  The answer is
    the same as without these shortcuts.
    """
    config = config or NeuralIdentifyConfig()
    left_px = as_array(left_px, (None, 2), "left_px")
    right_px = as_array(right_px, (None, 2), "right_px")
    P = np.asarray(points.points, dtype=np.float64).reshape(-1, 3)
    wanted = list(recognizer.names if names is None else names)
    maps = {
        "left": {int(b): i for i, b in enumerate(points.left_index)},
        "right": {int(b): i for i, b in enumerate(points.right_index)},
    }
    cams = {"left": (rig.left, left_px, None), "right": (rig.right, right_px, rig.T_cam_right)}
    poses = {n: MarkerPose.missing(n, timestamp) for n in wanted}
    chosen: dict[str, Candidate] = {}
    camera: dict[str, str] = {}
    mono: dict[str, MonocularEstimate] = {}
    point_index: dict[str, tuple[int, ...]] = {}
    taken: set[int] = set()
    depth_noise = config.centroid_noise_px * np.sqrt(2.0) / (rig.left.fx * rig.baseline)
    cache = FrameCache()  # clusters, network readings and SVD checks of this frame
    memo = cache.memo  # the SVD checks of this frame
    # the left image's whole clusters through the network with the right image's that share
    # their forward pass: the right image is read whenever a marker is still missing
    cache.prefetch(
        recognizer, [(c[0], c[1]) for c in cams.values()], MIN_LEDS_PROPOSED, SPLIT_MAX_DROP
    )

    def used_blobs(side: str) -> list[int]:
        return [b for b, i in maps[side].items() if i in taken]

    def free_blobs(side: str, n: int) -> Array:  # = np.setdiff1d(np.arange(n), used_blobs(side))
        keep = np.ones(n, dtype=bool)
        keep[[b for b in used_blobs(side) if 0 <= b < n]] = False
        return np.flatnonzero(keep)

    congruent: set[str] = set()  # verified only as a view another marker also shows
    for side, (cam, px, _) in cams.items():
        progress = True
        while progress:  # after each new pose the free blobs are re-clustered
            progress = False
            todo = [n for n in wanted if n not in point_index]
            free = free_blobs(side, len(px))
            if not todo or len(free) < MIN_POINTS:
                break
            px_free = px[free]
            groups = cache.clusters(recognizer, cam, px_free, None, SPLIT_MAX_DROP)
            largest = max((len(c) for c in groups), default=0)
            for drop in range(config.max_drop + 1):  # full clusters first, then without strays
                if largest - drop < MIN_LEDS_PROPOSED:
                    break  # no cluster keeps enough blobs at this or any deeper level
                props = recognizer.proposals(
                    cam, px_free, min_prob=config.min_class_prob, drops=(drop,), cache=cache
                )
                for cand in props:
                    if cand.name not in todo or cand.name in point_index:
                        continue
                    cand = cand._replace(indices=free[cand.indices])
                    res = _verify(recognizer, cand, maps[side], P, taken, config, depth_noise, memo)
                    if res is None:
                        continue
                    T, rms, used_leds, pidx = res
                    name = cand.name
                    if recognizer.congruent_with(name, used_leds) - set(point_index):
                        # another marker not yet found shows the same LED layout: no pose,
                        # the points are left to the other readings
                        congruent.add(name)
                        continue
                    full = len(used_leds) == len(recognizer.marker(name).leds)
                    status = MarkerStatus.OK if full else MarkerStatus.PARTIAL
                    leds_used = tuple(int(v) for v in used_leds)
                    poses[name] = MarkerPose(name, status, T, rms, leds_used, timestamp)
                    chosen[name], camera[name] = cand, side
                    point_index[name] = tuple(int(v) for v in pidx)
                    taken.update(int(v) for v in pidx)
                    progress = True
                if progress:
                    break
    for name in congruent - set(point_index):
        # as the geometric method: several markers explain these LEDs equally well
        poses[name] = MarkerPose(name, MarkerStatus.AMBIGUOUS, None, float("nan"), (), timestamp)
    if config.monocular:
        for side, (cam, px, T_cam_side) in cams.items():
            missing = [
                n
                for n in wanted
                if n not in point_index and not (n in mono and mono[n].pose.has_pose)
            ]
            if not missing:
                break
            ests = monocular_poses(
                recognizer,
                cam,
                px,
                missing,
                config.monocular_config,
                T_cam_side,
                side,
                timestamp,
                used_blobs(side),
                cache=cache,
            )
            for name, est in ests.items():
                if name in mono and not est.pose.has_pose:
                    continue
                mono[name] = est
                poses[name], chosen[name], camera[name] = est.pose, est.candidate, est.camera
    return NeuralIdentification(poses, chosen, camera, mono, point_index)
