"""Stereo correspondence and triangulation of LED centroids (paper III.B, Fig. 6b).

Both images' centroids are undistorted and **rectified** (``cv2.undistortPoints`` with the
rig's ``cv2.stereoRectify`` rotations): in the rectified pair a 3D point images on the
same row of both cameras (the epipolar constraint) with a disparity ``d = f B / Z``.

*Triangulation* in the rectified pair is the maximum-likelihood estimate for isotropic
centroid noise: the row is the mean of the two rows, the columns fix the disparity,
``Z = f B / d`` (the paper's stereo imaging model of Fig. 6b).  Each point's
reprojection error is ``|y_l − y_r| / 2`` [rectified px] — the residual left in each
image by the best 3D point.  Depth noise follows ``δZ = Z² δd / (f B)``.

*Matching* scores every left/right pair within ``epipolar_tol_px`` of the same row and
within the working depth range, then solves one global assignment
(``scipy.optimize.linear_sum_assignment``).  Several LEDs of a marker often share an
image row, so the epipolar cost alone cannot order them; a disparity-continuity term
(disparity close to that of the nearest unambiguous matches, i.e. neighbouring LEDs at a
similar depth) resolves those ties the way the ordering constraint would, and makes a
stray reflection that happens to lie on the row a poor candidate.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import linear_sum_assignment

from navigation.vision.blobs import Blobs
from navigation.vision.camera import StereoRig
from planning.errors import GeometryError, InputError, ShapeError
from planning.se3 import Array, as_array

#: Default working depth range of the tracker [m] (the paper's volume is ~0.3–0.8 m).
DEPTH_RANGE = (0.15, 2.5)

_BIG = 1.0e6


class StereoPoints(NamedTuple):
    """Triangulated points.

    points: (K, 3) positions in ``cam`` (left camera frame) [m].
    reproj_error_px: (K,) reprojection error of each point [rectified px].
    left_index, right_index: (K,) indices of the left / right centroids used.
    """

    points: Array
    reproj_error_px: Array
    left_index: np.ndarray
    right_index: np.ndarray

    @property
    def count(self) -> int:
        return int(self.points.shape[0])

    @staticmethod
    def empty() -> StereoPoints:
        return StereoPoints(
            np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.intp), np.zeros(0, np.intp)
        )


def _positive(x: object) -> bool:
    """True for a finite positive real scalar (plain ``math`` checks: ~20× cheaper than
    ``np.isfinite`` on a scalar)."""
    try:
        return math.isfinite(x) and x > 0  # type: ignore[arg-type, operator]
    except TypeError:
        return False


def _centroids(obj: Blobs | ArrayLike, name: str) -> Array:
    if isinstance(obj, Blobs):
        return obj.centroids
    if isinstance(obj, np.ndarray) and obj.dtype == np.float64 and obj.ndim == 2:
        if obj.shape[1] == 2 and np.isfinite(obj).all():
            return obj
    arr = np.asarray(obj, dtype=np.float64) if not isinstance(obj, np.ndarray) else obj
    if arr.ndim == 2 and arr.shape[0] == 0:
        return np.zeros((0, 2))
    return as_array(arr, (None, 2), name)


def rectified_pixels(rig: StereoRig, left: Array, right: Array) -> tuple[Array, Array]:
    """Rectified pixels of distorted left (N, 2) and right (M, 2) pixels (float64, finite),
    with the disparity axis moved to column 0."""
    rl = rig.rectify_pixels(left, "left")
    rr = rig.rectify_pixels(right, "right")
    if rig.rectification.axis == 1:
        rl = rl[:, ::-1]
        rr = rr[:, ::-1]
    return rl, rr


def points_from_rectified(rig: StereoRig, rl: Array, rr: Array) -> tuple[Array, Array]:
    """(points in cam [m], reprojection error [px]) of corresponding rows of
    :func:`rectified_pixels` with positive disparity."""
    rect = rig.rectification
    Z = rect.fb / (rl[:, 0] - rr[:, 0])
    h = np.empty((rl.shape[0], 3))
    h[:, 0] = rl[:, 0]
    h[:, 1] = (rl[:, 1] + rr[:, 1]) * 0.5
    h[:, 2] = 1.0
    points = (h @ rect.G.T) * Z[:, None]
    err = np.abs(rl[:, 1] - rr[:, 1]) * 0.5
    return points, err


def triangulate(rig: StereoRig, px_left: ArrayLike, px_right: ArrayLike) -> StereoPoints:
    """Triangulate corresponding centroids (distorted pixels) into points in ``cam`` [m].

    Raises :class:`ShapeError` on mismatched/malformed inputs and :class:`GeometryError`
    when a pair has zero or negative disparity (the point would be at or beyond infinity,
    or behind the rig).
    """
    left = _centroids(px_left, "px_left")
    right = _centroids(px_right, "px_right")
    if left.shape != right.shape:
        raise ShapeError(
            field="px_right",
            value=f"shape {right.shape}",
            expected=f"the shape of px_left {left.shape}",
        )
    if left.shape[0] == 0:
        return StereoPoints.empty()
    rl, rr = rectified_pixels(rig, left, right)
    valid = (rl[:, 0] - rr[:, 0]) * np.sign(rig.rectification.fb) > 0
    if not valid.all():
        bad = np.flatnonzero(~valid)
        raise GeometryError(
            field="px_right",
            value=f"pair(s) {bad[:5].tolist()} with non-positive disparity",
            expected="corresponding points in front of the rig (positive depth)",
        )
    points, err = points_from_rectified(rig, rl, rr)
    idx = np.arange(left.shape[0])
    return StereoPoints(points, err, idx, idx.copy())


def match_and_triangulate(
    rig: StereoRig,
    left: Blobs | ArrayLike,
    right: Blobs | ArrayLike,
    epipolar_tol_px: float = 1.5,
    depth_range: tuple[float, float] = DEPTH_RANGE,
    continuity_weight: float = 1.0,
    continuity_rel: float = 0.15,
    epipolar_sigma_px: float = 0.3,
) -> StereoPoints:
    """Match left/right centroids under the epipolar constraint and triangulate the pairs.

    Parameters
    ----------
    rig: the calibrated stereo rig.
    left, right: :class:`~navigation.vision.blobs.Blobs` or (N, 2) / (M, 2) distorted pixels.
    epipolar_tol_px: largest accepted row difference of a pair in the rectified images [px].
    depth_range: ``(z_min, z_max)`` plausible depths along the rectified optical axis [m].
    continuity_weight: weight of the disparity-continuity term (0 = epipolar cost only).
    continuity_rel: relative disparity change counted as one unit of that term.
    epipolar_sigma_px: expected row difference of a true pair (centroid noise, residual
        calibration error) [px]: the epipolar term is ``(Δy / epipolar_sigma_px)²``.

    Returns
    -------
    :class:`StereoPoints` of the accepted pairs, sorted by left index (at most one pair
    per centroid; unmatched centroids are dropped).
    """
    if not _positive(epipolar_tol_px):
        raise InputError(
            field="epipolar_tol_px", value=epipolar_tol_px, expected="a positive tolerance [px]"
        )
    z_min, z_max = (float(v) for v in depth_range)
    if not _positive(epipolar_sigma_px):
        raise InputError(
            field="epipolar_sigma_px", value=epipolar_sigma_px, expected="a positive value [px]"
        )
    if not (0 < z_min < z_max):
        raise InputError(field="depth_range", value=depth_range, expected="0 < z_min < z_max [m]")
    pl = _centroids(left, "left")
    pr = _centroids(right, "right")
    if pl.shape[0] == 0 or pr.shape[0] == 0:
        return StereoPoints.empty()
    rl, rr = rectified_pixels(rig, pl, pr)
    fb = rig.rectification.fb
    dy = rl[:, None, 1] - rr[None, :, 1]
    disp = rl[:, None, 0] - rr[None, :, 0]
    # Z = fb / d in [z_min, z_max]  <=>  d between fb / z_max and fb / z_min (same sign as fb).
    d_lo, d_hi = sorted((fb / z_max, fb / z_min))
    valid = (np.abs(dy) <= epipolar_tol_px) & (disp >= d_lo) & (disp <= d_hi)
    row_n = valid.sum(axis=1)
    col_n = valid.sum(axis=0)
    uniq = valid & (row_n[:, None] == 1) & (col_n[None, :] == 1)
    li, ri = uniq.nonzero()
    rows = (row_n > uniq.any(axis=1)).nonzero()[0]  # left points with a non-unique candidate
    if rows.size:
        cols = (col_n > uniq.any(axis=0)).nonzero()[0]
        sub_valid = valid.take(rows, 0).take(cols, 1)
        cost = dy.take(rows, 0).take(cols, 1) * (1.0 / epipolar_sigma_px)
        cost *= cost
        if continuity_weight > 0:
            d_ref = _reference_disparity(rl, rows, li, ri, disp, valid)
            inv_scale = 1.0 / np.maximum(continuity_rel * np.abs(d_ref), 2.0)
            rel = (disp.take(rows, 0).take(cols, 1) - d_ref[:, None]) * inv_scale[:, None]
            cost += continuity_weight * rel * rel
        cost[~sub_valid] = _BIG
        r_sub, c_sub = linear_sum_assignment(cost)
        keep = sub_valid[r_sub, c_sub]
        li = np.concatenate((li, rows[r_sub[keep]]))
        ri = np.concatenate((ri, cols[c_sub[keep]]))
        order = np.argsort(li, kind="stable")
        li, ri = li[order], ri[order]
    if li.size == 0:
        return StereoPoints.empty()
    points, err = points_from_rectified(rig, rl[li], rr[ri])
    return StereoPoints(points, err, li, ri)


def _reference_disparity(
    rl: Array, rows: np.ndarray, ui: np.ndarray, uj: np.ndarray, disp: Array, valid: np.ndarray
) -> Array:
    """For the left points ``rows``, the disparity expected from their neighbours.

    The unambiguous pairs ``(ui, uj)`` (each the only candidate of both its centroids) tell
    the depth of the scene around them: each left point takes the median disparity of the
    (up to 3) unambiguous pairs nearest to it in the image; without any, the median of
    all candidate pairs.
    """
    if ui.size == 0:
        return np.full(rows.size, float(np.median(disp[valid])))
    ud = disp[ui, uj]
    if ui.size <= 2:
        return np.full(rows.size, float(ud.mean()))
    diff = rl[rows, None, :] - rl[None, ui, :]
    d2 = (diff * diff).sum(axis=2)
    nearest = np.argpartition(d2, 2, axis=1)[:, :3]
    return np.sort(ud[nearest], axis=1)[:, 1]


__all__ = [
    "DEPTH_RANGE",
    "StereoPoints",
    "match_and_triangulate",
    "points_from_rectified",
    "rectified_pixels",
    "triangulate",
]
