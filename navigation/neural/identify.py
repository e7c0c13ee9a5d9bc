"""Stereo identification with the neural recognizer (``recognizer="neural"``).

The network is the paper's alternative (III.B.2.b) to the geometric "physical method"
(:mod:`navigation.identify`): it identifies the markers in the 2-D blobs of each camera and
labels every blob with its LED.  The labelled blobs carry over to the triangulated points
through the stereo match (``StereoPoints.left_index`` / ``right_index``), and the pose is the
exact SVD fit (Arun/Umeyama, :func:`navigation.rigid.rigid_fit`) on those LED↔point pairs,
followed by one re-association of every LED to its nearest unused point and a refit.  So the
network decides *which* marker and *which* LED; the accuracy of the pose is the triangulation's,
as for the geometric method.  A marker the network finds in one camera only, or whose blobs were
not matched in stereo, gets a monocular PnP pose (:mod:`navigation.neural.monocular`) if
``config.monocular``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import permutations
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from navigation.marker_pose import MarkerPose, MarkerStatus
from navigation.neural.features import MIN_POINTS
from navigation.neural.monocular import MonocularConfig, MonocularEstimate, monocular_poses
from navigation.neural.recognizer import Candidate
from navigation.rigid import rigid_fit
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
    for blob, led in zip(cand.indices, cand.leds):
        if led >= 0 and int(blob) in index_of_blob:
            leds.append(int(led))
            pts.append(index_of_blob[int(blob)])
    return np.asarray(leds, dtype=int), np.asarray(pts, dtype=int)


def _verify(recognizer, cand: Candidate, index_of_blob, P: Array, taken, config, depth_noise):
    """The SVD check of one proposal on the points not yet taken (``None``: it fails)."""
    leds, pts = _pairs(cand, index_of_blob)
    keep = np.array([p not in taken for p in pts], dtype=bool)
    if keep.sum() < MIN_POINTS:
        return None
    marker = recognizer.marker(cand.name)
    return fit_stereo(marker, P, leds[keep], pts[keep], taken, config, depth_noise)


#: Most LED assignments :func:`refine_labels` scores in one batch.
MAX_ASSIGNMENTS = 5040


def refine_labels(model: Array, pts: Array, leds: Array, normal=None) -> Array:
    """The exact geometric refinement of the network's LED labels on triangulated points.

    Every one-to-one assignment of the k points (k, 3) to the marker's LEDs ``model`` (n, 3) is
    fitted in one batched SVD (:func:`navigation.identify.batch_rigid_fit`) and the one with the
    lowest RMS — among non-collinear fits whose LEDs face the camera — replaces ``leds``.  A
    strongly tilted 4-LED view can be read with two LEDs swapped by the network (three
    collinear LEDs plus one are affine images of each other); in 3-D only one fits.  Skipped
    (the network's labels kept) when there are more than ``MAX_ASSIGNMENTS`` assignments.
    """
    from navigation.identify import batch_rigid_fit

    n, k = len(model), len(leds)
    count = int(np.prod(np.arange(n - k + 1, n + 1)))
    if k < 3 or count > MAX_ASSIGNMENTS:
        return leds
    perms = np.array(list(permutations(range(n), k)), dtype=int)
    fit = batch_rigid_fit(model[perms], np.broadcast_to(pts, (len(perms), k, 3)))
    ok = fit.sv[:, 1] > 1e-2 * fit.sv[:, 0]
    if normal is not None:
        n_cam = fit.R @ np.asarray(normal, dtype=np.float64)
        ok &= np.all(-(pts @ n_cam.T).T / np.linalg.norm(pts, axis=1) > 0.0, axis=1)
    if not ok.any():
        return leds
    best = int(np.argmin(np.where(ok, fit.rms, np.inf)))
    return perms[best]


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
    return float(
        np.clip(config.rms_sigmas * z * z * depth_noise, config.min_rms_gate, config.max_rms)
    )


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
    leds = refine_labels(model, points[pts], leds, marker.normal)
    try:
        fit = rigid_fit(points[pts], model[leds])
    except GeometryError:
        return None
    T = fit.T_a_b
    # re-associate every LED to its nearest free point (catches blobs the network left out)
    pred = model @ T[:3, :3].T + T[:3, 3]
    free = np.array([i for i in range(len(points)) if i not in taken], dtype=int)
    if len(free):
        d = np.linalg.norm(pred[:, None] - points[free][None], axis=2)
        new_leds, new_pts, used = [], [], set()
        for k in np.argsort(d.min(1)):
            j = int(np.argmin(d[k]))
            if d[k, j] <= config.reassociate_tol and int(free[j]) not in used:
                new_leds.append(int(k))
                new_pts.append(int(free[j]))
                used.add(int(free[j]))
        if len(new_leds) >= config.min_leds:
            leds, pts = np.asarray(new_leds), np.asarray(new_pts)
            try:
                fit = rigid_fit(points[pts], model[leds])
            except GeometryError:
                return None
            T = fit.T_a_b
    sub = model[leds] - model[leds].mean(0)
    if np.linalg.svd(sub, compute_uv=False)[1] / np.sqrt(len(leds)) < config.min_spread / 2:
        return None
    if fit.rms > rms_gate(config, points[pts], depth_noise):
        return None
    if marker.normal is not None:
        n_cam = T[:3, :3] @ np.asarray(marker.normal, dtype=np.float64)
        p = points[pts]
        if np.any(-(p @ n_cam) / np.linalg.norm(p, axis=1) <= config.min_facing_cos):
            return None
    order = np.argsort(leds)
    return T, fit.rms, leds[order], pts[order]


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
    ``points``: their :class:`~navigation.stereo.StereoPoints`; ``names``: restrict to these
    markers.  The left camera's blobs are read first, the right camera's (those whose points no
    pose used) only when markers are still missing.  The recognizer's proposals (cluster
    subsets read as each marker of probability ≥ ``config.min_class_prob``,
    :meth:`~navigation.neural.recognizer.NeuralRecognizer.proposals`) are verified by the SVD
    fit (residual gate, facing) in order of probability, a point serving one marker only — so
    where the 2-D views of two markers are alike (a strongly tilted 4-LED view) or a stray
    sits in the cluster, the 3-D geometry decides.  Markers still missing then get a monocular
    pose if ``config.monocular``.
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

    def used_blobs(side: str) -> list[int]:
        return [b for b, i in maps[side].items() if i in taken]

    congruent: set[str] = set()  # verified only as a view another marker also shows
    for side, (cam, px, _) in cams.items():
        progress = True
        while progress:  # after each new pose the free blobs are re-clustered
            progress = False
            for drop in range(config.max_drop + 1):  # full clusters first, then without strays
                todo = [n for n in wanted if n not in point_index]
                free = np.setdiff1d(np.arange(len(px)), used_blobs(side))
                if not todo or len(free) < MIN_POINTS:
                    break
                props = recognizer.proposals(
                    cam, px[free], min_prob=config.min_class_prob, drops=(drop,)
                )
                for cand in props:
                    if cand.name not in todo or cand.name in point_index:
                        continue
                    cand = cand._replace(indices=free[cand.indices])
                    res = _verify(recognizer, cand, maps[side], P, taken, config, depth_noise)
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
            )
            for name, est in ests.items():
                if name in mono and not est.pose.has_pose:
                    continue
                mono[name] = est
                poses[name], chosen[name], camera[name] = est.pose, est.candidate, est.camera
    return NeuralIdentification(poses, chosen, camera, mono, point_index)
