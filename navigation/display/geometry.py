"""Geometry the display draws: cylinders and their silhouettes, distances to segments, and
the instrument models (handpiece with bit, digitizer) placed at a tracked tip pose.

Everything is in metres.  A :class:`Cylinder` is a segment ``p0``–``p1`` with a radius; the
orthographic silhouette of a cylinder is the convex hull of its two projected end circles
(exact), and the projection of a ball-swept tube (a nerve canal with its margin) is the 2-D
set within the radius of the projected centre line (exact for orthographic projection).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from planning import se3
from planning.errors import InputError
from planning.se3 import Array

MM = 1e-3


class Cylinder(NamedTuple):
    """A solid cylinder: axis from ``p0`` to ``p1`` [m] and ``radius`` [m]."""

    p0: Array
    p1: Array
    radius: float


def perpendicular_basis(axis: ArrayLike) -> tuple[Array, Array]:
    """Two unit vectors ``u``, ``v`` with ``(u, v, axis/|axis|)`` right-handed orthonormal."""
    z = np.asarray(axis, dtype=np.float64)
    z = z / np.linalg.norm(z)
    h = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = h - (h @ z) * z
    u /= np.linalg.norm(u)
    return u, np.cross(z, u)


def circle(center: ArrayLike, axis: ArrayLike, radius: float, n: int = 24) -> Array:
    """``n`` points [m] of the circle of ``radius`` about ``axis`` through ``center``."""
    u, v = perpendicular_basis(axis)
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.asarray(center, float) + radius * (np.outer(np.cos(t), u) + np.outer(np.sin(t), v))


def cylinder_points(cyl: Cylinder, n: int = 16) -> Array:
    """(2n, 3) points of both end circles."""
    axis = cyl.p1 - cyl.p0
    if np.linalg.norm(axis) < 1e-12:
        axis = np.array([0.0, 0.0, 1.0])
    return np.vstack([circle(cyl.p0, axis, cyl.radius, n), circle(cyl.p1, axis, cyl.radius, n)])


def convex_hull_2d(points: ArrayLike) -> Array:
    """Convex hull (counter-clockwise, (m, 2)) of 2-D points by Andrew's monotone chain;
    degenerate inputs give the extreme points (a segment or a single point)."""
    pts = np.unique(np.round(np.asarray(points, dtype=np.float64), 12), axis=0)
    if len(pts) <= 2:
        return pts

    def cross(o: Array, a: Array, b: Array) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    lower: list[Array] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[Array] = []
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def segments_distance(points: ArrayLike, a: ArrayLike, b: ArrayLike) -> Array:
    """Distance from each of ``points`` (N, d) to the nearest of the segments ``a[m]–b[m]``
    (M, d); any dimension d.  Returns (N,)."""
    P = np.asarray(points, dtype=np.float64)
    A = np.atleast_2d(np.asarray(a, dtype=np.float64))
    B = np.atleast_2d(np.asarray(b, dtype=np.float64))
    best = np.full(len(P), np.inf)
    for ai, bi in zip(A, B):
        d = bi - ai
        dd = float(d @ d)
        t = np.zeros(len(P)) if dd < 1e-30 else np.clip((P - ai) @ d / dd, 0.0, 1.0)
        dist = np.linalg.norm(P - ai - t[:, None] * d, axis=1)
        np.minimum(best, dist, out=best)
    return best


def in_cylinder(points: ArrayLike, cyl: Cylinder) -> Array:
    """Boolean mask of the 3-D ``points`` (N, 3) inside the solid cylinder."""
    P = np.asarray(points, dtype=np.float64)
    d = cyl.p1 - cyl.p0
    L = float(np.linalg.norm(d))
    z = d / L
    rel = P - cyl.p0
    t = rel @ z
    radial = np.linalg.norm(rel - t[:, None] * z, axis=1)
    return (t >= 0.0) & (t <= L) & (radial <= cyl.radius)


def _positive(value: float, name: str, lo: float, hi: float) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
        raise InputError(
            field=f"instrument.{name}", value=value, expected=f"{lo:g}–{hi:g} m (metres)"
        )
    return float(value)


@dataclass(frozen=True)
class InstrumentModel:
    """Drawn shapes of the handpiece and the digitizer, in their tip frames [m].

    The bit runs from the tip (z = 0) back along −z for ``bit_length``; the contra-angle
    head sits above it (``head_height``, ``head_diameter``); the body leaves the head's
    centre along ``body_direction`` (tip frame, default along +x, rising 10°) for
    ``body_length``.  The tip-frame roll comes from the tool-tip calibration; the body
    direction is a drawing assumption, not a measured quantity.  The digitizer is a stylus
    of ``stylus_length`` and ``stylus_diameter`` along −z of its tip frame.
    """

    bit_length: float = 16 * MM
    head_height: float = 12 * MM
    head_diameter: float = 10 * MM
    body_length: float = 45 * MM
    body_diameter: float = 9 * MM
    body_direction: tuple[float, float, float] = (
        math.cos(math.radians(10.0)),
        0.0,
        -math.sin(math.radians(10.0)),
    )
    stylus_length: float = 90 * MM
    stylus_diameter: float = 3 * MM

    def __post_init__(self) -> None:
        for name in ("bit_length", "head_height", "head_diameter", "body_length"):
            _positive(getattr(self, name), name, 1 * MM, 300 * MM)
        _positive(self.body_diameter, "body_diameter", 1 * MM, 50 * MM)
        _positive(self.stylus_length, "stylus_length", 5 * MM, 400 * MM)
        _positive(self.stylus_diameter, "stylus_diameter", 0.3 * MM, 20 * MM)
        d = se3.as_array(self.body_direction, (3,), "instrument.body_direction")
        if np.linalg.norm(d) < 1e-9:
            raise InputError(
                field="instrument.body_direction", value=d, expected="a non-zero direction"
            )

    def drill(self, T_ct_tip: Array, bit_diameter: float) -> tuple[Cylinder, Cylinder, Cylinder]:
        """(bit, head, body) cylinders in ct for the tip pose ``T_ct_tip``."""
        T = np.asarray(T_ct_tip, dtype=np.float64)
        o, z = T[:3, 3], T[:3, 2]
        top = o - self.bit_length * z
        head_top = top - self.head_height * z
        d = np.asarray(self.body_direction, dtype=np.float64)
        d = T[:3, :3] @ (d / np.linalg.norm(d))
        centre = top - 0.5 * self.head_height * z
        return (
            Cylinder(o, top, 0.5 * bit_diameter),
            Cylinder(top, head_top, 0.5 * self.head_diameter),
            Cylinder(centre, centre + self.body_length * d, 0.5 * self.body_diameter),
        )

    def digitizer(self, T_ct_dtip: Array) -> Cylinder:
        """The stylus cylinder in ct for the digitizer-tip pose."""
        T = np.asarray(T_ct_dtip, dtype=np.float64)
        o, z = T[:3, 3], T[:3, 2]
        return Cylinder(o, o - self.stylus_length * z, 0.5 * self.stylus_diameter)
