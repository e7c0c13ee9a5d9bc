"""Which views of a marker set no method can tell apart: congruent LED subsets.

With LEDs hidden, a marker shows a subset of its LEDs; if a proper rigid motion (keeping the LED
normal, so the view still faces the camera) maps that subset onto a subset of *another* marker,
the two views are identical in 3-D — and in every image.  On the 20 mm grid of the default T, L
and Seven this happens for 5 of the 15 one-hidden views (T without LED 0 ≡ Seven without LED 4;
T without 2 ≡ L without 0 ≡ Seven without 0) and for most two-hidden ones (the design analysis of
:mod:`navigation.markers.geometry`).  Recognizers report such views ``ambiguous`` unless the other
candidate markers are already found elsewhere in the frame, and the benchmarks leave them out of
the class accuracy.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import combinations, permutations

import numpy as np

from navigation.neural.features import MIN_POINTS
from planning.se3 import Array

_CONGRUENT_CACHE: dict[tuple, dict[tuple[int, int], frozenset[int]]] = {}


def _view_key(markers: Sequence) -> tuple:
    return tuple(
        (
            np.round(np.asarray(m.leds), 6).tobytes(),
            None if m.normal is None else tuple(np.round(m.normal, 6)),
        )
        for m in markers
    )


def congruent_views(
    markers: Sequence, max_hidden: int = 2, tol: float = 0.5e-3
) -> list[tuple[int, int]]:
    """The views (marker index, bit mask of visible LEDs) with ≤ ``max_hidden`` LEDs hidden
    that are congruent — a proper rigid motion maps them onto each other within ``tol`` [m],
    keeping the LED normal — to a view of *another* marker.  From such a view alone no
    recognizer, geometric or neural, can tell the marker (the default T/L/Seven have 5 such
    views out of 15 with one LED hidden, see :mod:`navigation.markers.geometry`)."""
    return sorted(congruent_partners(markers, max_hidden, tol))


def congruent_partners(
    markers: Sequence, max_hidden: int = 2, tol: float = 0.5e-3
) -> dict[tuple[int, int], frozenset[int]]:
    """(marker index, visible-LED bit mask) → the other markers with a congruent view (see
    :func:`congruent_views`).  Cached per marker set."""
    key = (_view_key(markers), max_hidden, tol)
    if key in _CONGRUENT_CACHE:
        return _CONGRUENT_CACHE[key]
    views = []  # (marker, bits, sorted distances, points)
    for c, m in enumerate(markers):
        leds = np.asarray(m.leds, dtype=np.float64)
        n = len(leds)
        for k in range(0, min(max_hidden, n - MIN_POINTS) + 1):
            for hidden in combinations(range(n), k):
                keep = [i for i in range(n) if i not in hidden]
                bits = int(sum(1 << i for i in keep))
                pts = leds[keep]
                d = np.sort(np.linalg.norm(pts[:, None] - pts[None], axis=2).ravel())
                views.append((c, bits, d, pts))
    found: dict[tuple[int, int], set[int]] = {}

    def link(ca: int, ba: int, cb: int, bb: int) -> None:
        found.setdefault((ca, ba), set()).add(cb)
        found.setdefault((cb, bb), set()).add(ca)

    for (ca, ba, da, pa), (cb, bb, db, pb) in combinations(views, 2):
        if ca == cb or len(pa) != len(pb) or np.abs(da - db).max() > 2 * tol:
            continue
        na, nb = markers[ca].normal, markers[cb].normal
        if _collinear(pa, tol) and _collinear(pb, tol):
            link(ca, ba, cb, bb)  # a line: any roll about it fits
            continue
        for perm in permutations(range(len(pb))):
            R, _, rms = _kabsch(pa, pb[list(perm)])
            if rms > tol:
                continue
            if (
                na is not None
                and nb is not None
                and np.dot(R @ np.asarray(nb), np.asarray(na)) < 0.99
            ):
                continue
            link(ca, ba, cb, bb)
            break
    out = {k: frozenset(v) for k, v in found.items()}
    _CONGRUENT_CACHE[key] = out
    return out


def _collinear(p: Array, tol: float) -> bool:
    return bool(np.linalg.svd(p - p.mean(0), compute_uv=False)[1] < tol)


def _kabsch(a: Array, b: Array) -> tuple[Array, Array, float]:
    """Proper rotation R and t minimising ‖a − (R b + t)‖ (degenerate sets allowed)."""
    ca, cb = a.mean(0), b.mean(0)
    H = (b - cb).T @ (a - ca)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0])
    R = Vt.T @ D @ U.T
    t = ca - R @ cb
    rms = float(np.sqrt(np.mean(np.sum((a - (b @ R.T + t)) ** 2, axis=1))))
    return R, t, rms
