"""Predicted tip error of a tracked instrument from its marker design (West & Maurer 2004).

A tool tip ``d`` from the LED centroid of a marker whose ``N`` LEDs are each localised with
isotropic noise σ (per axis) has, to first order, the target registration error of the
rigid fit (West & Maurer, IEEE TMI 23(5), 2004, eq. 6):

    TRE²(d) ≈ (3σ²/N) · (1 + ⅓ Σ_k d_k² / f_k²)

with ``f_k`` the RMS distance of the LEDs from the marker's principal axis ``k`` and ``d_k``
the tip's distance from that axis.  :func:`tip_error` evaluates it exactly (the full
first-order covariance of :mod:`navigation.tracking.pose_covariance`'s isotropic case, whose
trace is that formula) for a tip along the marker's normal and for the worst in-plane
direction.  The lever arm matters most: a planar marker rotates poorly about an axis in its
plane through few LEDs (the L's single foot LED), and that rotation times ``d`` dominates.
Units: m.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from navigation.markers.geometry import MarkerGeometry
from planning.errors import InputError
from planning.se3 import Array


class TipError(NamedTuple):
    """Predicted RMS tip error [m] of one design.

    name: the design.  offset: the tip's distance from the LED centroid [m].
    sigma: per-axis LED noise [m].  along_normal: tip on the marker's normal.
    in_plane_worst: tip in the marker plane, in the worst direction.
    in_plane_best: the same, best direction.
    """

    name: str
    offset: float
    sigma: float
    along_normal: float
    in_plane_worst: float
    in_plane_best: float


def tre_at(q: Array, d: Array, sigma: float) -> float:
    """First-order RMS error [m] of the point ``d`` (relative to the centroid) for centred
    LEDs ``q`` with isotropic per-axis noise ``sigma``."""
    n = len(q)
    A = np.eye(3) * float(np.sum(q * q)) - q.T @ q
    X = np.array([[0.0, -d[2], d[1]], [d[2], 0.0, -d[0]], [-d[1], d[0], 0.0]])
    cov = sigma**2 / n * np.eye(3) + X @ (sigma**2 * np.linalg.pinv(A)) @ X.T
    return math.sqrt(max(float(np.trace(cov)), 0.0))


def tip_error(marker: MarkerGeometry, offset: float, sigma: float) -> TipError:
    """:class:`TipError` of ``marker`` for a tip ``offset`` [m] from its LED centroid and
    LED noise ``sigma`` [m] per axis (module docstring).

    Raises:
        InputError: a negative or non-finite offset or noise.
    """
    for name, v in (("offset", offset), ("sigma", sigma)):
        if not (math.isfinite(v) and v >= 0):
            raise InputError(field=name, value=v, expected="a finite value ≥ 0 m")
    q = marker.leds - marker.leds.mean(axis=0)
    _, _, Vt = np.linalg.svd(q)
    normal = Vt[2] if marker.normal is None else np.asarray(marker.normal, dtype=float)
    u, v = Vt[0], Vt[1]
    angles = np.linspace(0.0, math.pi, 181)
    in_plane = [tre_at(q, offset * (math.cos(a) * u + math.sin(a) * v), sigma) for a in angles]
    return TipError(
        marker.name, float(offset), float(sigma),
        tre_at(q, offset * normal, sigma), max(in_plane), min(in_plane),
    )  # fmt: skip


__all__ = ["TipError", "tip_error", "tre_at"]
