"""Monocular fallback: a marker seen by one camera only → pose by PnP, status ``monocular``.

Stereo triangulation needs both images.  When one camera loses a marker (occluded by the hand,
outside its field of view, LEDs turned past its emission cone) the other still sees the LEDs; the
neural recognizer (:mod:`navigation.neural.recognizer`) identifies the marker and which blob is
which LED, and the pose follows from the 2-D/3-D correspondences by Perspective-n-Point
(:func:`navigation.neural.pnp.solve_pnp`: seeds, refinement, facing and the network's rotation
prior, and the expected accuracy — depth error along the line of sight ≈ 2–3× stereo's).

Here: each network reading of a cluster is solved by PnP and the readings compete
(:func:`estimate_monocular`, class margin and congruent views → ``ambiguous``); the proposals of
one camera claim their blobs in turn (:func:`monocular_poses`); and the markers the stereo
identification missed are looked for in each camera's unexplained blobs, the estimate with the
smaller expected depth error kept (:func:`monocular_fallback`).  :class:`MonocularEstimate`
carries ``depth_sigma`` and ``lateral_sigma`` [m] so that guidance can continue or hold by policy.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from navigation.markers.pose import MarkerPose, MarkerStatus
from navigation.neural.candidates import Candidate
from navigation.neural.framecache import FrameCache
from navigation.neural.pnp import MonocularConfig, PnPSolution, solve_pnp
from planning.se3 import Array, as_array, compose


class MonocularEstimate(NamedTuple):
    """A monocular marker result: the :class:`MarkerPose` (status ``monocular`` with the pose in
    ``cam``, or ``ambiguous`` without a pose), which camera saw it, the PnP solution (in that
    camera's frame), the network reading it came from and ``class_margin``: how much worse
    (−2 log-likelihood: PnP cost − 2 ln p_class) the best reading as another marker is."""

    pose: MarkerPose
    camera: str
    solution: PnPSolution
    candidate: Candidate
    class_margin: float = float("inf")


def estimate_from_candidate(
    camera,
    px: ArrayLike,
    candidate: Candidate,
    marker,
    config: MonocularConfig | None = None,
    T_cam_camera: ArrayLike | None = None,
    camera_name: str = "left",
    timestamp: float = 0.0,
) -> MonocularEstimate | None:
    """PnP pose of one recognized ``candidate`` (indices into ``px``) of ``marker``.

    ``T_cam_camera``: pose of the camera used in ``cam`` (identity for the left camera,
    ``rig.T_cam_right`` for the right one); the returned pose is in ``cam``.
    """
    px = as_array(px, (None, 2), "px")
    sel = candidate.leds >= 0
    idx = candidate.indices[sel]
    led = candidate.leds[sel]
    leds = np.asarray(marker.leds, dtype=np.float64)
    hints = [
        (candidate.R_cam_marker, candidate.flip_confidence),
        (candidate.R_cam_marker_flip, 1.0 - candidate.flip_confidence),
    ]
    sol = solve_pnp(camera, px[idx], leds[led], marker.normal, hints, config)
    if sol is None:
        return None
    T_cam = (
        sol.T_camera_marker if T_cam_camera is None else compose(T_cam_camera, sol.T_camera_marker)
    )
    f = float(camera.K[0, 0])
    rms_m = sol.reproj_rms_px * float(sol.T_camera_marker[2, 3]) / f
    order = np.argsort(led)
    pose = MarkerPose(
        marker.name,
        MarkerStatus.MONOCULAR,
        T_cam,
        rms_m,
        tuple(int(v) for v in led[order]),
        timestamp,
    )
    return MonocularEstimate(pose, camera_name, sol, candidate)


def estimate_monocular(
    recognizer,
    camera,
    px: ArrayLike,
    cluster: Candidate,
    config: MonocularConfig | None = None,
    T_cam_camera: ArrayLike | None = None,
    camera_name: str = "left",
    timestamp: float = 0.0,
) -> MonocularEstimate | None:
    """The monocular pose of one recognized cluster, choosing among the network's readings.

    Every reading of ``cluster`` as a marker with probability ≥ ``config.min_class_prob``
    (:meth:`NeuralRecognizer.alternatives`) is solved by PnP; the one with the lowest
    ``cost − 2 ln p_class`` wins.  A view that fits another marker almost as well (margin below
    ``config.min_class_margin``: strongly tilted 4-LED views of the 20 mm grid patterns are
    affine images of each other), or whose LEDs are congruent to a view of another marker, is
    reported ``ambiguous`` without a pose rather than guessed.
    """
    config = config or MonocularConfig()
    scored = []
    for alt in recognizer.alternatives(cluster, config.min_class_prob):
        est = estimate_from_candidate(
            camera,
            px,
            alt,
            recognizer.marker(alt.name),
            config,
            T_cam_camera,
            camera_name,
            timestamp,
        )
        if est is not None:
            total = est.solution.cost - 2.0 * np.log(max(alt.confidence, 1e-9))
            scored.append((total, est))
    if not scored:
        return None
    scored.sort(key=lambda s: s[0])
    best_total, best = scored[0]
    others = [t for t, e in scored[1:] if e.pose.name != best.pose.name]
    margin = float(others[0] - best_total) if others else float("inf")
    best = best._replace(class_margin=margin)
    congruent = recognizer.is_congruent(best.pose.name, best.pose.leds_used)
    if margin < config.min_class_margin or congruent:
        p = best.pose
        amb = MarkerPose(p.name, MarkerStatus.AMBIGUOUS, None, float("nan"), (), timestamp)
        best = best._replace(pose=amb)
    return best


def unexplained_blobs(
    camera,
    px: Array,
    poses: Sequence[MarkerPose],
    markers: Mapping[str, object],
    T_camera_cam: Array | None,
    tol_px: float,
) -> Array:
    """Indices of the blobs ``px`` not within ``tol_px`` of an LED of an already posed marker."""
    keep = np.ones(len(px), dtype=bool)
    for pose in poses:
        if not pose.has_pose or pose.name not in markers:
            continue
        T = pose.T_cam_marker if T_camera_cam is None else compose(T_camera_cam, pose.T_cam_marker)
        p = np.asarray(markers[pose.name].leds) @ T[:3, :3].T + T[:3, 3]
        p = p[p[:, 2] > 1e-3]
        if len(p) == 0 or len(px) == 0:
            continue
        proj = np.asarray(camera.project(p), dtype=np.float64)
        d = np.linalg.norm(px[:, None] - proj[None], axis=2).min(1)
        keep &= d > tol_px
    return np.flatnonzero(keep)


def monocular_poses(
    recognizer,
    camera,
    px: ArrayLike,
    names: Sequence[str] | None = None,
    config: MonocularConfig | None = None,
    T_cam_camera: ArrayLike | None = None,
    camera_name: str = "left",
    timestamp: float = 0.0,
    exclude: Sequence[int] = (),
    cache: FrameCache | None = None,
) -> dict[str, MonocularEstimate]:
    """Monocular estimates of the markers ``names`` (default: all the network's) among one
    camera's blobs ``px`` (N, 2) [px], blobs ``exclude`` left out; ``cache``: the
    :class:`~navigation.neural.framecache.FrameCache` of the frame, if any.

    The recognizer's proposals (:meth:`NeuralRecognizer.proposals`, subsets of clusters, most
    probable first) are verified by PnP in turn (:func:`estimate_monocular`: reprojection gate,
    facing, class margin); a verified one claims its blobs.  Returns name → estimate (status
    ``monocular``, or ``ambiguous`` without a pose).
    """
    config = config or MonocularConfig()
    px = as_array(px, (None, 2), "px")
    wanted = set(recognizer.names if names is None else names)
    free = np.setdiff1d(np.arange(len(px)), np.asarray(exclude, dtype=int))
    out: dict[str, MonocularEstimate] = {}
    if len(free) < config.min_leds or not wanted:
        return out
    # verify the proposals (most probable first), then keep the verified ones with the most
    # LEDs and the lowest cost, a blob serving one marker
    cache = FrameCache() if cache is None else cache
    groups = cache.clusters(recognizer, camera, px[free], None, 3)  # = proposals' split
    clusters = [frozenset(int(b) for b in free[c]) for c in groups]
    verified: list[tuple[int, float, frozenset, MonocularEstimate]] = []
    tried: set[frozenset] = set()
    for prop in recognizer.proposals(camera, px[free], min_leds=config.min_leds, cache=cache):
        blobs = frozenset(int(b) for b in free[prop.indices])
        if blobs in tried:
            continue
        whole = any(blobs == c for c in clusters)
        if not whole and prop.confidence < config.subset_min_prob:
            continue
        tried.add(blobs)
        if len(tried) > config.max_proposals:
            break
        prop = prop._replace(indices=free[prop.indices])
        est = estimate_monocular(
            recognizer, camera, px, prop, config, T_cam_camera, camera_name, timestamp
        )
        if est is not None:
            cost = est.solution.cost - 2.0 * np.log(max(est.candidate.confidence, 1e-9))
            verified.append((-len(blobs), cost, blobs, est))
    verified.sort(key=lambda v: (v[0], v[1]))
    used: set[int] = set()
    for _n, _cost, blobs, est in verified:
        name = est.pose.name
        if blobs & used or name in out:
            continue
        used |= blobs
        if name in wanted:
            out[name] = est
    return out


def monocular_fallback(
    recognizer,
    rig,
    left_px: ArrayLike,
    right_px: ArrayLike,
    found: Mapping[str, MarkerPose],
    timestamp: float = 0.0,
    config: MonocularConfig | None = None,
    names: Sequence[str] | None = None,
) -> dict[str, MonocularEstimate]:
    """Monocular poses for the markers without a pose in ``found`` (name → MarkerPose).

    The blobs of each camera that no posed marker explains go to :func:`monocular_poses`; a
    marker estimated from both cameras keeps the posed estimate with the smaller expected depth
    error.  ``rig`` is a :class:`~navigation.vision.camera.StereoRig`.  This is the fallback for the
    geometric identification; :func:`navigation.neural.identify.identify_neural` has it built in.
    """
    config = config or MonocularConfig()
    wanted = set(recognizer.names if names is None else names)
    missing = sorted(n for n in wanted if not (n in found and found[n].has_pose))
    if not missing:
        return {}
    by_name = {m.name: m for m in recognizer.markers}
    posed = [p for p in found.values() if p.has_pose]  # their blobs are not reused
    best: dict[str, MonocularEstimate] = {}
    sides = (
        ("left", rig.left, left_px, None, None),
        ("right", rig.right, right_px, rig.T_right_cam, rig.T_cam_right),
    )
    for side, cam, px, T_side_cam, T_cam_side in sides:
        px = as_array(px, (None, 2), f"{side}_px")
        keep = unexplained_blobs(cam, px, posed, by_name, T_side_cam, config.explained_px)
        exclude = np.setdiff1d(np.arange(len(px)), keep)
        ests = monocular_poses(
            recognizer, cam, px, missing, config, T_cam_side, side, timestamp, exclude
        )
        for name, est in ests.items():
            if name not in best or _better(est, best[name]):
                best[name] = est
    return best


def _better(a: MonocularEstimate, b: MonocularEstimate) -> bool:
    """A posed estimate beats an ambiguous one; between posed ones the smaller depth σ wins."""
    if a.pose.has_pose != b.pose.has_pose:
        return a.pose.has_pose
    return a.solution.depth_sigma < b.solution.depth_sigma


__all__ = [
    "MonocularConfig",
    "MonocularEstimate",
    "PnPSolution",
    "estimate_from_candidate",
    "estimate_monocular",
    "monocular_fallback",
    "monocular_poses",
    "solve_pnp",
    "unexplained_blobs",
]
