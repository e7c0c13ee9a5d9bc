"""Monocular fallback: a marker seen by one camera only → pose by PnP, status ``monocular``.

Stereo triangulation needs both images.  When one camera loses a marker (occluded by the hand,
outside its field of view, LEDs turned past its emission cone) the other still sees the LEDs; the
neural recognizer (:mod:`navigation.neural.recognizer`) identifies the marker and which blob is
which LED, and the pose follows from the 2-D/3-D correspondences by Perspective-n-Point:

1. candidate solutions: ``cv2.solvePnPGeneric`` on undistorted normalised coordinates with
   ``SOLVEPNP_SQPNP`` (its minima) and, for planar markers with ≥ 4 LEDs, ``SOLVEPNP_IPPE``
   (both solutions of the planar two-fold ambiguity), plus one solution started from each of
   the network's two rotation hypotheses (translation by linear least squares for it);
2. each refined by Levenberg–Marquardt (``cv2.solvePnPRefineLM``) on the distorted pixels;
3. LEDs must lie in front of the camera and face it (emission side), as in the geometric method;
4. the choice minimises ``Σ r²/σ_px² + min_k (θ_k²/σ_prior² − 2 ln p_k)``: the reprojection
   residuals ``r`` [px] plus a prior from the network — ``θ_k`` is the angle to its rotation
   (k = 1) or to the planar-flip alternative (k = 2), ``p_k`` its flip-head probability.  The
   prior rejects the wrong P3P/SQPnP minima and the roll errors; between the two flip
   solutions, reprojection (i.e. perspective) decides when it can, the network's flip head
   when perspective is too weak (small tilt, far marker).

**Expected accuracy** (first order, reported with every estimate): the pose covariance is
``σ_px² (JᵀJ)⁻¹`` with ``J`` the projection Jacobian (``cv2.projectPoints``).  The depth is
measured only through the marker's apparent size, so along the line of sight the error is about
``Z² σ_px / (f · s)`` with ``s`` the marker's extent — for the 40–60 mm patterns, ≈ 2–3× the
stereo depth error of the 120 mm baseline rig (``Z² σ_px √2 / (f B)``) and it grows with Z²;
lateral errors stay ≈ stereo's.  :class:`MonocularEstimate` carries ``depth_sigma`` and
``lateral_sigma`` [m] so that guidance can continue or hold by policy.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from navigation.marker_pose import MarkerPose, MarkerStatus
from navigation.neural.framecache import FrameCache
from navigation.neural.recognizer import Candidate
from planning.errors import InputError
from planning.se3 import Array, as_array, compose, rotation_angle


@dataclass(frozen=True)
class MonocularConfig:
    """Tolerances of the monocular pose (px for image quantities, rad, m)."""

    centroid_noise_px: float = 0.1  #: assumed centroid σ for the covariance [px]
    max_reproj_px: float = 0.4  #: RMS reprojection gate [px] (4 × the design centroid noise)
    prior_sigma: float = np.radians(15.0)  #: σ of the network's coarse rotation [rad]
    min_facing_cos: float = 0.0  #: LEDs must face the camera: n·(−p̂) > this
    min_leds: int = 4  #: fewest LEDs (4: 3 points leave the P3P ambiguity to the network)
    min_spread: float = 2.0e-3  #: LEDs within this [m] of a line are degenerate
    explained_px: float = 3.0  #: blobs this close to a known marker's LED are not reused
    min_class_prob: float = 0.02  #: network readings at least this probable are tried
    min_class_margin: float = 6.0  #: −2 log-likelihood lead over another marker, else ambiguous
    distance_range: tuple[float, float] = (0.15, 1.5)  #: plausible marker distance [m]
    subset_min_prob: float = 0.5  #: class probability a proposal that dropped blobs needs
    max_proposals: int = 60  #: proposals verified per camera

    def __post_init__(self) -> None:
        for name in ("centroid_noise_px", "max_reproj_px", "prior_sigma", "min_spread"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InputError(field=f"MonocularConfig.{name}", value=v, expected="> 0")
        if self.min_leds < 3:
            raise InputError(field="MonocularConfig.min_leds", value=self.min_leds, expected="≥ 3")


class PnPSolution(NamedTuple):
    """A refined PnP pose: ``T_camera_marker`` (4×4, [m]) in the frame of the camera used, its
    reprojection RMS [px], the covariance-based 1σ errors: ``depth_sigma`` along the line of
    sight [m], ``lateral_sigma`` across it [m], ``rotation_sigma`` [rad]; ``alternative_ratio``:
    cost of the best *other* solution over this one's (≫ 1 = unambiguous; ≈ 1 = flip tie);
    ``cost``: the minimised ``Σ r²/σ_px² + prior`` (a −2 log-likelihood)."""

    T_camera_marker: Array
    reproj_rms_px: float
    depth_sigma: float
    lateral_sigma: float
    rotation_sigma: float
    alternative_ratio: float
    cost: float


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


def _rt_to_T(rvec: Array, tvec: Array) -> Array:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))[0]
    T[:3, 3] = np.asarray(tvec, dtype=np.float64).ravel()
    return T


def _translation_for(R: Array, obj: Array, xy: Array) -> Array:
    """Least-squares translation given the rotation: ``x_i (r3·p + tz) = r1·p + tx`` etc."""
    p = obj @ R.T
    n = len(obj)
    A = np.zeros((2 * n, 3))
    b = np.zeros(2 * n)
    A[0::2, 0] = -1.0
    A[0::2, 2] = xy[:, 0]
    b[0::2] = p[:, 0] - xy[:, 0] * p[:, 2]
    A[1::2, 1] = -1.0
    A[1::2, 2] = xy[:, 1]
    b[1::2] = p[:, 1] - xy[:, 1] * p[:, 2]
    return np.linalg.lstsq(A, b, rcond=None)[0]


def solve_pnp(
    camera,
    px: ArrayLike,
    leds: ArrayLike,
    normal: ArrayLike | None = None,
    hints: Sequence[tuple[ArrayLike, float]] = (),
    config: MonocularConfig | None = None,
) -> PnPSolution | None:
    """Pose of a marker from LED↔blob correspondences in one camera (see the module docstring).

    ``px`` (n, 2) distorted pixels, ``leds`` (n, 3) the matching LEDs [m] in the marker frame,
    ``normal`` the LED emission direction in the marker frame (None = omnidirectional),
    ``hints`` the network's rotation hypotheses of the marker in this camera with their
    probabilities, ``[(R, p), (R_flip, 1 − p)]``.  Returns ``None`` when no solution passes
    (too few / collinear LEDs, reprojection above the gate, facing).
    """
    config = config or MonocularConfig()
    px = as_array(px, (None, 2), "px")
    obj = as_array(leds, (len(px), 3), "leds")
    n = len(px)
    if n < max(3, config.min_leds):
        return None
    centred = obj - obj.mean(0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[1] / np.sqrt(n) < config.min_spread / 2:
        return None  # collinear LEDs: the roll about their line is unobservable
    planar = sv[2] / np.sqrt(n) < 1e-4
    K, dist = np.asarray(camera.K, dtype=np.float64), np.asarray(camera.dist, dtype=np.float64)
    img = px.reshape(-1, 1, 2)
    # seeds on undistorted normalised coordinates (K = I, no distortion): IPPE's two planar
    # solutions and SQPnP's minima; the refinement below then uses the full camera model
    xy = np.asarray(camera.normalize(px), dtype=np.float64)
    nimg = xy.reshape(-1, 1, 2)
    seeds: list[tuple[Array, Array]] = []
    methods = [cv2.SOLVEPNP_SQPNP] + ([cv2.SOLVEPNP_IPPE] if planar and n >= 4 else [])
    for flags in methods:
        try:
            _, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, nimg, np.eye(3), None, flags=flags)
        except cv2.error:
            continue
        seeds.extend((r.ravel(), t.ravel()) for r, t in zip(rvecs, tvecs))
    hints = [(np.asarray(R, dtype=np.float64), float(p)) for R, p in hints]
    for R0, _ in hints:
        seeds.append((cv2.Rodrigues(R0)[0].ravel(), _translation_for(R0, obj, xy)))
    sigma = config.centroid_noise_px
    normal_m = None if normal is None else np.asarray(normal, dtype=np.float64)
    sols: list[tuple[float, Array, Array, float]] = []
    for rvec, tvec in seeds:
        try:
            r, t = cv2.solvePnPRefineLM(
                obj, img, K, dist, rvec.reshape(3, 1).copy(), tvec.reshape(3, 1).copy()
            )
        except cv2.error:
            continue
        T = _rt_to_T(r, t)
        p = obj @ T[:3, :3].T + T[:3, 3]
        lo, hi = config.distance_range
        if np.any(p[:, 2] <= 0.01) or not lo <= np.linalg.norm(T[:3, 3]) <= hi:
            continue
        if normal_m is not None:
            n_cam = T[:3, :3] @ normal_m
            facing = -(p @ n_cam) / np.linalg.norm(p, axis=1)
            if np.any(facing <= config.min_facing_cos):
                continue
        proj = cv2.projectPoints(obj, r, t, K, dist)[0].reshape(-1, 2)
        res2 = float(np.sum((proj - px) ** 2))
        rms = float(np.sqrt(res2 / n))
        if rms > config.max_reproj_px:
            continue
        cost = res2 / sigma**2
        if hints:
            cost += min(
                (rotation_angle(R0.T @ T[:3, :3]) / config.prior_sigma) ** 2
                - 2.0 * np.log(max(prob, 1e-6))
                for R0, prob in hints
            )
        sols.append((cost, r.ravel(), t.ravel(), rms))
    if not sols:
        return None
    sols.sort(key=lambda s: s[0])
    cost, r, t, rms = sols[0]
    T = _rt_to_T(r, t)
    other = [
        s[0]
        for s in sols[1:]
        if rotation_angle(_rt_to_T(s[1], s[2])[:3, :3].T @ T[:3, :3]) > np.radians(2.0)
    ]
    ratio = float(min(other) / max(cost, 1e-9)) if other else float("inf")
    _, J = cv2.projectPoints(obj, r, t, K, dist)
    J6 = J[:, :6]
    s_eff = max(sigma, rms)
    try:
        cov = s_eff**2 * np.linalg.inv(J6.T @ J6)
    except np.linalg.LinAlgError:
        return None
    u = t / np.linalg.norm(t)
    ct = cov[3:, 3:]
    depth = float(np.sqrt(max(u @ ct @ u, 0.0)))
    lateral = float(np.sqrt(max(np.trace(ct) - depth**2, 0.0) / 2.0))
    rot = float(np.sqrt(max(np.trace(cov[:3, :3]), 0.0)))
    return PnPSolution(T, rms, depth, lateral, rot, ratio, float(cost))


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
    error.  ``rig`` is a :class:`~navigation.camera.StereoRig`.  This is the fallback for the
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


def rotation_error_axes(R_true: Array, R_est: Array) -> Array:
    """Per-axis rotation error [rad]: the rotation-vector components of ``R_trueᵀ R_est`` (the
    error about the marker's own X, Y, Z axes, the paper's Rx, Ry, Rz of Fig. 9)."""
    return np.abs(Rotation.from_matrix(np.asarray(R_true).T @ np.asarray(R_est)).as_rotvec())
