"""Paired-point rigid fit by SVD (Arun et al. 1987; Umeyama 1991), with the reflection guard.

Used for the marker pose ("pose by SVD", paper III.B.2.a) and for paired-point
registration (``F_reg``).  Finds ``T_a_b`` minimising ``Σ w_i ‖p_a,i − T_a_b p_b,i‖²``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from planning.errors import GeometryError, ShapeError
from planning.se3 import Array, as_array


class RigidFit(NamedTuple):
    """Result of :func:`rigid_fit`.

    ``T_a_b`` maps the ``b`` points onto the ``a`` points; ``residuals`` [m] are the
    per-point distances ``‖p_a,i − T_a_b p_b,i‖`` and ``rms`` [m] their root mean square.
    ``condition`` is the ratio of the two largest singular values of the centred ``b``
    points to the smallest non-trivial one (large = nearly collinear).
    """

    T_a_b: Array
    rms: float
    residuals: Array
    condition: float


def rigid_fit(
    points_a: ArrayLike,
    points_b: ArrayLike,
    weights: ArrayLike | None = None,
    max_condition: float = 1e6,
) -> RigidFit:
    """Least-squares rigid transform ``T_a_b`` with ``p_a ≈ T_a_b @ p_b``.

    Needs ≥ 3 non-collinear pairs.  The determinant guard ``diag(1, 1, det(UVᵀ))``
    forbids reflections, so planar point sets give a proper rotation.

    Raises
    ------
    ShapeError
        Mismatched or malformed point arrays.
    GeometryError
        Fewer than 3 pairs, or the ``b`` points are collinear (condition above
        ``max_condition``; the message gives the figure).
    """
    pa = as_array(points_a, (None, 3), "points_a")
    pb = as_array(points_b, (None, 3), "points_b")
    if pa.shape != pb.shape:
        raise ShapeError(
            field="points_b", value=f"{len(pb)} points", expected=f"{len(pa)} points like points_a"
        )
    n = len(pa)
    if n < 3:
        raise GeometryError(field="points", value=f"{n} pairs", expected="at least 3 point pairs")
    if weights is None:
        w = np.full(n, 1.0 / n)
    else:
        w = as_array(weights, (n,), "weights")
        if np.any(w < 0) or w.sum() <= 0:
            raise GeometryError(
                field="weights", value=w, expected="non-negative weights with a positive sum"
            )
        w = w / w.sum()
    ca = w @ pa
    cb = w @ pb
    qa = pa - ca
    qb = pb - cb
    sv = np.linalg.svd(qb * np.sqrt(w)[:, None], compute_uv=False)
    condition = float(sv[0] / sv[1]) if sv[1] > 0 else float("inf")
    if condition > max_condition:
        raise GeometryError(
            field="points_b",
            value=f"condition {condition:.3g}",
            expected=f"non-collinear points (condition ≤ {max_condition:.3g})",
        )
    H = (qb * w[:, None]).T @ qa
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    D = np.diag([1.0, 1.0, d if d != 0 else 1.0])
    R = Vt.T @ D @ U.T
    t = ca - R @ cb
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    residuals = np.linalg.norm(pa - (pb @ R.T + t), axis=1)
    rms = float(np.sqrt(np.mean(residuals**2)))
    return RigidFit(T, rms, residuals, condition)
