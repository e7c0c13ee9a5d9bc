"""Batched least-squares rigid fits by SVD (Arun et al. 1987; Umeyama 1991).

The math of :func:`navigation.markers.rigid.rigid_fit` vectorised over a stack of small problems
(identification fits hundreds of LED↔point hypotheses per frame in one call), and the
collinearity tests of LED subsets.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from planning.se3 import Array


class BatchFit(NamedTuple):
    """Result of :func:`batch_rigid_fit` for B problems at once.

    Attributes:
        R: (B, 3, 3) rotations, ``p ≈ R @ m + t``.
        t: (B, 3) translations [m].
        residuals: (B, n, 3) vectors ``p − (R m + t)`` [m] (zero where the weight is 0).
        rms: (B,) RMS residual over the weighted LEDs [m].
        sv: (B, 3) singular values of the cross-covariance (``sv[1]/sv[0]`` ≈ 0 for
            collinear LEDs).
        centroid: (B, 3) the weighted centroid of the points [m].
    """

    R: Array
    t: Array
    residuals: Array
    rms: Array
    sv: Array
    centroid: Array | None = None


def batch_rigid_fit(model: Array, points: Array, weights: Array | None = None) -> BatchFit:
    """Least-squares rigid fits ``points ≈ R·model + t`` for a stack of problems.

    The same math as :func:`navigation.markers.rigid.rigid_fit` (Arun et al. 1987, Umeyama 1991;
    determinant guard ``diag(1, 1, det(V Uᵀ))`` against reflections), vectorised over the
    first axis.  Used by identification where hundreds of small fits per frame must cost
    one SVD call.

    Args:
        model: (B, n, 3) model points [m].
        points: (B, n, 3) measured points [m].
        weights: (B, n) with 0 for unused rows (binary weights in practice), or None.

    Returns:
        The B fits.
    """
    model = np.asarray(model, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    if weights is None:
        w = None
        wsum: Array | float = float(model.shape[1])
        cm = model.mean(axis=1)
        cp = points.mean(axis=1)
        qm = model - cm[:, None, :]
        wq = qm
    else:
        w = np.asarray(weights, dtype=np.float64)
        wsum = np.maximum(w.sum(axis=1), 1e-300)
        wt = w[:, None, :]
        cm = (wt @ model)[:, 0] / wsum[:, None]
        cp = (wt @ points)[:, 0] / wsum[:, None]
        qm = model - cm[:, None, :]
        wq = qm * w[:, :, None]
    H = wq.transpose(0, 2, 1) @ (points - cp[:, None, :])
    U, sv, Vt = svd_stack(H)
    V = Vt.transpose(0, 2, 1)
    Ut = U.transpose(0, 2, 1)
    R = V @ Ut
    flip = det_stack(R) < 0  # a reflection: flip the axis of the smallest singular value
    if flip.any():
        # V diag(1, 1, ±1) Uᵀ for all at once: the fits not flipped are multiplied by an
        # exact 1, so they keep their rotation bit for bit
        V = V.copy()
        V[:, :, 2] *= (1.0 - 2.0 * flip)[:, None]
        R = V @ Ut
    t = cp - (R @ cm[:, :, None])[:, :, 0]
    res = points - model @ R.transpose(0, 2, 1) - t[:, None, :]
    if w is None:
        rms = np.sqrt(np.einsum("bnk,bnk->b", res, res) / wsum)
    else:
        res *= (w > 0)[:, :, None]
        r2 = np.einsum("bnk,bnk->bn", res, res)
        r2 *= w
        rms = np.sqrt(r2.sum(axis=1) / wsum)
    return BatchFit(R, t, res, rms, sv, cp)


def svd_stack(H: Array) -> tuple[Array, Array, Array]:
    """``np.linalg.svd`` of a (B, 3, 3) stack, through its gufunc when numpy exposes it
    (the wrapper's checks cost more than the decomposition of such small matrices).

    Args:
        H: (B, 3, 3) float64 matrices.

    Returns:
        ``U`` (B, 3, 3), the singular values (B, 3) descending, ``Vᵀ`` (B, 3, 3).
    """
    if _SVD_F is not None:
        return _SVD_F(H, signature="d->ddd")
    return np.linalg.svd(H)


def det_stack(R: Array) -> Array:
    """``np.linalg.det`` of a (B, 3, 3) stack, through its gufunc when numpy exposes it.

    Args:
        R: (B, 3, 3) float64 matrices.

    Returns:
        (B,) determinants.
    """
    return _DET(R, signature="d->d") if _DET is not None else np.linalg.det(R)


try:  # the gufuncs behind np.linalg.svd / det (numpy ≥ 1.x keeps them here)
    from numpy.linalg import _umath_linalg

    _SVD_F = getattr(_umath_linalg, "svd_f", None)
    _DET = getattr(_umath_linalg, "det", None)
except ImportError:  # pragma: no cover - other numpy layouts
    _SVD_F = _DET = None


def is_collinear(points: Array, tol: float = 2e-3) -> bool:
    """Whether all ``points`` lie within ``tol`` of one line.

    Args:
        points: (n, 3) points [m].
        tol: largest distance from the line [m].

    Returns:
        True when they do, or when there are fewer than 3.
    """
    if len(points) < 3:
        return True
    q = points - points.mean(axis=0)
    _, _, vt = np.linalg.svd(q)
    off = q - np.outer(q @ vt[0], vt[0])
    return bool(np.sqrt(np.einsum("ij,ij->i", off, off)).max() < tol)


def is_fragile(points: Array, tol: float = 2e-3) -> bool:
    """Whether the pose from ``points`` hinges on one of them.

    Args:
        points: (n, 3) points [m].
        tol: collinearity tolerance [m] (:func:`is_collinear`).

    Returns:
        True when removing one point leaves the others collinear (or the points are
        collinear already).
    """
    if is_collinear(points, tol):
        return True
    return any(is_collinear(np.delete(points, i, axis=0), tol) for i in range(len(points)))


__all__ = ["BatchFit", "batch_rigid_fit", "det_stack", "is_collinear", "is_fragile", "svd_stack"]
