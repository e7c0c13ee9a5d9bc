"""Exact closest points of segments and polylines (Ericson, *Real-Time Collision Detection*
§5.1.9): the distance :func:`planning.safety.check` measures clearances with."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from planning.se3 import Array


class ClosestPoints(NamedTuple):
    """Closest points of two segments: ``distance`` [m], parameters ``s``, ``t`` in [0, 1]
    and the points ``c1 = p1 + s (q1 − p1)``, ``c2 = p2 + t (q2 − p2)``."""

    distance: float
    s: float
    t: float
    c1: Array
    c2: Array


def segment_segment(p1: ArrayLike, q1: ArrayLike, p2: ArrayLike, q2: ArrayLike) -> ClosestPoints:
    """Exact closest points between segments ``p1q1`` and ``p2q2`` (either may be a point)."""
    p1, q1, p2, q2 = (np.asarray(v, dtype=np.float64) for v in (p1, q1, p2, q2))
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = float(d1 @ d1), float(d2 @ d2), float(d2 @ r)
    tiny = 1e-24
    if a <= tiny and e <= tiny:
        s = t = 0.0
    elif a <= tiny:
        s, t = 0.0, float(np.clip(f / e, 0.0, 1.0))
    else:
        c = float(d1 @ r)
        if e <= tiny:
            s, t = float(np.clip(-c / a, 0.0, 1.0)), 0.0
        else:
            b = float(d1 @ d2)
            denom = a * e - b * b
            s = float(np.clip((b * f - c * e) / denom, 0.0, 1.0)) if denom > 1e-12 * a * e else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t, s = 0.0, float(np.clip(-c / a, 0.0, 1.0))
            elif t > 1.0:
                t, s = 1.0, float(np.clip((b - c) / a, 0.0, 1.0))
    c1, c2 = p1 + s * d1, p2 + t * d2
    return ClosestPoints(float(np.linalg.norm(c1 - c2)), s, float(t), c1, c2)


def segment_polyline(p: ArrayLike, q: ArrayLike, polyline: ArrayLike) -> ClosestPoints:
    """Closest points between segment ``pq`` and a polyline (``t`` indexes the polyline
    continuously: segment ``i`` covers ``[i, i + 1]``)."""
    pts = np.asarray(polyline, dtype=np.float64)
    best: ClosestPoints | None = None
    for i in range(len(pts) - 1):
        cp = segment_segment(p, q, pts[i], pts[i + 1])
        if best is None or cp.distance < best.distance:
            best = cp._replace(t=i + cp.t)
    assert best is not None  # polylines have ≥ 2 points (validated)
    return best
