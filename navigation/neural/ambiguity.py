"""Which one-camera views no recognizer can tell apart: the maximum-likelihood ceiling.

:mod:`navigation.neural.congruence` finds the LED subsets that are the *same* in 3-D — no view
from any camera separates them.  One camera loses more: four coplanar LEDs of which three are
collinear and equally spaced (most 4-LED views of the T, L and Seven) are all affine images of
each other, the midpoint being the only affine invariant.  A 2-D view is close to an affine
image (weak perspective; a 60 mm marker at 0.5 m departs from it by ~1 px), and an affine map
of positive determinant is a view of the marker plane at *some* tilt: its singular values are
``s`` and ``s·cos(tilt)``.  So once the tilt range admits the shear that maps one layout onto
another, a view of the T without its foot is explained, within the centroid noise, by a
tilted L without one LED — and what is left to separate them is the perspective, a fraction
of a pixel.

:func:`ml_confusion` makes this a number.  For a view (blob pixels, true marker, visible LEDs)
it fits every alternative hypothesis — every other marker, every subset of as many LEDs, every
LED order — by PnP over the pose range of the data set (distance, tilt, LEDs facing the
camera) and compares the best alternative's χ² with the true hypothesis's.  A view whose best
alternative fits at least as well is misread by the maximum-likelihood classifier (flat pose
prior) that knows the noise; a view whose alternative is less than ten times less likely is
*twinned* — no recognizer can be sure of it, and of two twin views (the same image from two
markers) at most one is read right.  This is not a strict ceiling: a recognizer that learned
the pose prior (the network) picks, between twins, the more probable pose — on the default
markers the frontal T without LED 3 over the Seven without LED 1 tilted ~50° — and so beats
the flat-prior classifier at small tilt and loses to it at large tilt.  Candidate hypotheses are screened by the affine
residual (cheap, vectorised) and only the ``top`` best per view go to PnP (the affine residual
orders them faithfully: the perspective terms are small).

Units: pixels [px] for image quantities, m and rad otherwise.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import combinations, permutations
from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import ArrayLike

from planning.errors import InputError
from planning.se3 import Array, as_array


class Hypotheses(NamedTuple):
    """All (marker, ordered LED subset) hypotheses of ``n`` image points.

    ``marker`` (H,) marker index; ``leds`` (H, n) LED indices in that marker; ``obj`` (H, n, 3)
    the LEDs [m]; ``residual_maker`` (H, n, n) ``I − hat`` of the affine fit on the LEDs'
    marker-plane coordinates (None rows for non-planar subsets are excluded)."""

    marker: Array
    leds: Array
    obj: Array
    residual_maker: Array


class Confusion(NamedTuple):
    """One view's verdict: ``true_cost`` / ``alt_cost`` the χ² (Σ residual² / σ²) of the true
    hypothesis and of the best alternative in the pose range (inf when none fits — the true
    one too when its LEDs are collinear: then no PnP, but nothing else explains the view
    either); ``alt_marker`` the marker index of that alternative (−1 none).  ``confused``
    when an alternative fits at least as well."""

    true_cost: float
    alt_cost: float
    alt_marker: int
    T_cam_alt: Array | None = None  #: the alternative's pose [m] (its LED subset's frame)

    @property
    def confused(self) -> bool:
        return bool(np.isfinite(self.alt_cost) and self.alt_cost <= self.true_cost)

    def twinned(self, max_ratio: float = 10.0) -> bool:
        """The alternative is at most ``max_ratio`` times less likely than the truth
        (``Δχ² ≤ 2 ln max_ratio``): no recognizer can be sure of this view."""
        return bool(
            np.isfinite(self.alt_cost) and self.alt_cost <= self.true_cost + 2.0 * np.log(max_ratio)
        )


def hypotheses(markers: Sequence, n: int) -> Hypotheses:
    """Every ordered choice of ``n`` LEDs of every marker (planar marker layouts)."""
    if n < 4:
        raise InputError(field="n", value=n, expected="≥ 4 image points (PnP with a check)")
    mk, ld, ob, rm = [], [], [], []
    for c, m in enumerate(markers):
        leds = np.asarray(m.leds, dtype=np.float64)
        for sub in combinations(range(len(leds)), n):
            pts = leds[list(sub)]
            centred = pts - pts.mean(0)
            _, sv, Vt = np.linalg.svd(centred)
            if sv[-1] > 1e-6 * max(sv[0], 1e-12):
                continue  # not coplanar: outside this analysis
            uv = centred @ Vt[:2].T
            A = np.hstack([uv, np.ones((n, 1))])
            resid = np.eye(n) - A @ np.linalg.pinv(A)
            for perm in permutations(sub):
                mk.append(c)
                ld.append(perm)
                ob.append(leds[list(perm)])
                order = [sub.index(p) for p in perm]
                rm.append(resid[np.ix_(order, order)])
    if not mk:
        raise InputError(field="markers", value=len(markers), expected=f"a subset of {n} LEDs")
    return Hypotheses(np.asarray(mk), np.asarray(ld), np.asarray(ob), np.asarray(rm))


def _flipped(rvec: Array, tvec: Array, obj: Array) -> tuple[Array, Array]:
    """The planar-flip partner of a pose: the marker tilted the other way about the line of
    sight to its centre (same weak-perspective image), as a PnP seed."""
    R = cv2.Rodrigues(rvec)[0]
    c_obj = obj.mean(0)
    c_cam = R @ c_obj + tvec.ravel()
    z = c_cam / np.linalg.norm(c_cam)
    V = np.linalg.svd(np.eye(3) - np.outer(z, z))[0]
    V = np.column_stack([V[:, 0], np.cross(z, V[:, 0]), z])
    D = np.diag([1.0, 1.0, -1.0])
    R_f = V @ D @ V.T @ R @ D
    return cv2.Rodrigues(R_f)[0], (c_cam - R_f @ c_obj).reshape(3, 1)


def _pnp_cost(
    camera,
    px: Array,
    obj: Array,
    normal: Array | None,
    sigma: float,
    max_tilt: float,
    distance_range: tuple[float, float],
    min_facing_cos: float,
) -> tuple[float, Array | None]:
    """Smallest χ² of ``obj`` ↔ ``px`` over the PnP minima inside the pose range, with its pose
    ``T_cam_marker`` ((inf, None) if none)."""
    K, dist = np.asarray(camera.K, dtype=np.float64), np.asarray(camera.dist, dtype=np.float64)
    xy = np.asarray(camera.normalize(px), dtype=np.float64).reshape(-1, 1, 2)
    best, T_best = np.inf, None
    try:  # SQPnP: IPPE's homography is degenerate with three collinear LEDs
        _, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, xy, np.eye(3), None, flags=cv2.SOLVEPNP_SQPNP)
    except cv2.error:
        return best, T_best
    seeds = [(r.reshape(3, 1), t.reshape(3, 1)) for r, t in zip(rvecs, tvecs)]
    seeds += [_flipped(r, t, obj) for r, t in seeds]
    lo, hi = distance_range
    for r0, t0 in seeds:
        try:
            r, t = cv2.solvePnPRefineLM(obj, px.reshape(-1, 1, 2), K, dist, r0.copy(), t0.copy())
        except cv2.error:
            continue
        R = cv2.Rodrigues(r)[0]
        p = obj @ R.T + t.ravel()
        centre = p.mean(0)
        if np.any(p[:, 2] <= 0.0) or not lo <= np.linalg.norm(centre) <= hi:
            continue
        if normal is not None:
            n_cam = R @ normal
            los = centre / np.linalg.norm(centre)
            if -float(n_cam @ los) < np.cos(max_tilt):
                continue
            if np.any(-(p @ n_cam) / np.linalg.norm(p, axis=1) <= min_facing_cos):
                continue
        proj = cv2.projectPoints(obj, r, t, K, dist)[0].reshape(-1, 2)
        cost = float(np.sum((proj - px) ** 2)) / sigma**2
        if cost < best:
            best, T_best = cost, np.eye(4)
            T_best[:3, :3], T_best[:3, 3] = R, t.ravel()
    return best, T_best


def ml_confusion(
    camera,
    markers: Sequence,
    px: ArrayLike,
    true_marker: int,
    true_leds: ArrayLike,
    sigma_px: float,
    *,
    max_tilt: float = np.radians(62.0),
    distance_range: tuple[float, float] = (0.28, 0.85),
    min_facing_cos: float = float(np.cos(np.radians(70.0))),
    top: int = 24,
    table: Hypotheses | None = None,
) -> Confusion:
    """The maximum-likelihood verdict on one view (module docstring).

    ``px`` (n, 2) the view's blob centroids [px] (distorted, as detected); ``true_leds`` (n,)
    the LED index of each blob in marker ``true_marker``; ``sigma_px`` the centroid noise σ
    [px]; ``max_tilt`` [rad], ``distance_range`` [m] and ``min_facing_cos`` the pose range an
    alternative must respect (the data set's, with a little slack); ``top`` alternatives per
    view go to PnP after the affine screen (on the default markers the best alternative ranks
    at most 13th by its affine residual whenever it fits within 100 χ²).  ``table``:
    precomputed :func:`hypotheses`.
    """
    px = as_array(px, (None, 2), "px")
    n = len(px)
    leds = np.asarray(true_leds, dtype=np.int64).reshape(-1)
    if len(leds) != n:
        raise InputError(field="true_leds", value=len(leds), expected=f"{n} LED indices")
    if not (np.isfinite(sigma_px) and sigma_px > 0):
        raise InputError(field="sigma_px", value=sigma_px, expected="> 0 [px]")
    if not 0 <= true_marker < len(markers):
        raise InputError(field="true_marker", value=true_marker, expected=f"0..{len(markers) - 1}")
    table = table or hypotheses(markers, n)
    normals = [None if m.normal is None else np.asarray(m.normal, float) for m in markers]
    m_true = markers[true_marker]
    args = (sigma_px, max_tilt, distance_range, min_facing_cos)
    obj_true = np.asarray(m_true.leds, dtype=np.float64)[leds]
    true_cost, _ = _pnp_cost(camera, px, obj_true, normals[true_marker], *args)
    xy = np.asarray(camera.normalize(px), dtype=np.float64)
    xy = (xy - xy.mean(0)) / max(float(np.linalg.norm(xy - xy.mean(0))), 1e-12)
    aff = np.einsum("hij,jk->hik", table.residual_maker, xy)
    score = np.sum(aff**2, axis=(1, 2))
    other = np.flatnonzero(table.marker != true_marker)
    order = other[np.argsort(score[other])][:top]
    alt_cost, alt_marker, alt_T = np.inf, -1, None
    for h in order:
        c = int(table.marker[h])
        cost, T = _pnp_cost(camera, px, table.obj[h], normals[c], *args)
        if cost < alt_cost:
            alt_cost, alt_marker, alt_T = cost, c, T
    return Confusion(true_cost, alt_cost, alt_marker, alt_T)
