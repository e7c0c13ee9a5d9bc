"""Perspective-n-Point in one camera: LED↔blob correspondences → marker pose [m], expected error.

The pose of a marker seen by one camera follows from the 2-D/3-D correspondences the neural
recognizer (:mod:`navigation.neural.recognizer`) gives; :func:`solve_pnp` computes it and
:mod:`navigation.neural.monocular` wraps it into the monocular fallback:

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
lateral errors stay ≈ stereo's.  :class:`PnPSolution` (and so
:class:`~navigation.neural.monocular.MonocularEstimate`) carries ``depth_sigma`` and
``lateral_sigma`` [m] so that guidance can continue or hold by policy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from planning.errors import InputError
from planning.se3 import Array, as_array, rotation_angle


@dataclass(frozen=True)
class MonocularConfig:
    """Tolerances of the monocular pose (px for image quantities, rad, m): the PnP gates used
    here and the proposal verification of :mod:`navigation.neural.monocular`."""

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


def rotation_error_axes(R_true: Array, R_est: Array) -> Array:
    """Per-axis rotation error [rad]: the rotation-vector components of ``R_trueᵀ R_est`` (the
    error about the marker's own X, Y, Z axes, the paper's Rx, Ry, Rz of Fig. 9)."""
    return np.abs(Rotation.from_matrix(np.asarray(R_true).T @ np.asarray(R_est)).as_rotvec())
