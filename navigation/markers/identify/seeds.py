"""Seeds of the geometric identification: congruent LED triangles, grown to whole markers.

Steps 2–3 of :mod:`navigation.markers.identify.identifier` (paper III.B.2), on the distance
matrix of the triangulated points, never on point combinations:

* **Model tables** (built once per marker set, :func:`triangle_tables`): every ordered,
  non-collinear LED triangle of every marker, sorted by its first side.  The *primary*
  table holds only a small set of triangles per marker such that every view of at least
  ``max(min(4, n), n − 2)`` of its n LEDs contains one (:func:`primary_triangles`).
* **Detected triangles** (:func:`detected_triangles`): point pairs whose length matches
  some model segment within its tolerance (:func:`segment_tolerances`: both points' error
  ellipsoids projected on the segment) form a graph, whose triangles are listed.
* **Lookup** (:func:`lookup_seeds`): ``searchsorted`` of each detected triangle's first
  side in the table, then the other two sides → seeds (marker, 3 LEDs ↔ 3 points).
* **Extension** (:func:`extend_seeds`): each seed grows to all LEDs of its marker — for
  each LED, the neighbour point whose distances to the three seed points match that LED's
  model distances best (normalised by their tolerances, each within 1) — then duplicate
  correspondences are removed (:func:`resolve_duplicates`, :func:`unique_rows`).

Lengths in metres.  Padded arrays use a sentinel point index ``K`` (one past the last
point) and a sentinel distance :data:`FAR_M` that no measured segment matches.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from navigation.markers.geometry import MarkerGeometry
from planning.se3 import Array

FAR_M = 1.0e3  # [m] a "distance" no measured segment matches


class TriangleTable(NamedTuple):
    """Ordered model LED triangles sorted by their first side (read-only arrays).

    Attributes:
        j: (R,) marker index of each triangle.
        ikl: (R, 3) its LED indices.
        s: (R, 3) its sides ``|ik|, |kl|, |li|`` [m].
        s0: (R,) the first side, sorted ascending (the ``searchsorted`` key).
    """

    j: Array
    ikl: Array
    s: Array
    s0: Array


class SeedTables(NamedTuple):
    """Everything the seed search needs of a marker set (:func:`seed_tables`).

    Attributes:
        all: every ordered non-collinear LED triangle (stage B).
        primary: the primary triangles only (stage A, :func:`primary_triangles`).
        segments: sorted unique LED-to-LED lengths of all markers [m] (read-only).
        radius: largest marker extent plus 10 mm [m]: points farther apart are never
            LEDs of one marker.
    """

    all: TriangleTable
    primary: TriangleTable
    segments: Array
    radius: float


class DetectedTriangles(NamedTuple):
    """Detected triangles (a < b < c) of matching segments, with their tolerances.

    Attributes:
        abc: (T, 3) point indices, ascending.
        s: (T, 3) sides ``|ab|, |bc|, |ca|`` [m].
        tol: (T, 3) the sides' length tolerances [m].
    """

    abc: Array
    s: Array
    tol: Array


# --- model tables (construction) ----------------------------------------------------------


def led_triangles(m: MarkerGeometry) -> list[tuple[int, int, int]]:
    """Unordered LED triangles of ``m`` that are not nearly collinear (twice the area at
    least 5 % of the longest side squared)."""
    D = m.distances
    out = []
    for tri in itertools.combinations(range(m.n_leds), 3):
        p = m.leds[list(tri)]
        area2 = np.linalg.norm(np.cross(p[1] - p[0], p[2] - p[0]))
        i, k, l = tri
        if area2 >= 0.05 * max(D[i, k], D[k, l], D[l, i]) ** 2:
            out.append(tri)
    return out


def primary_triangles(
    m: MarkerGeometry, tris: list[tuple[int, int, int]], all_sides: Array
) -> list[tuple[int, int, int]]:
    """A small set of triangles such that every view of ``m`` with at least
    ``max(min(4, n), n − 2)`` LEDs contains one (greedy set cover; distinctive and
    well-shaped triangles first).  ``all_sides``: (T, 3) sorted sides [m] of the
    triangles of every marker (a triangle with fewer twins there is more distinctive)."""
    n = m.n_leds
    size = max(min(4, n), n - 2)
    views = [set(v) for v in itertools.combinations(range(n), size)]
    D = m.distances

    def rank(tri: tuple[int, int, int]) -> tuple[float, float]:
        i, k, l = tri
        sides = np.sort([D[i, k], D[k, l], D[l, i]])
        twins = int(np.sum(np.all(np.abs(all_sides - sides) < 1e-3, axis=1)))
        return (twins, -sides[0])

    order = sorted(tris, key=rank)
    chosen: list[tuple[int, int, int]] = []
    uncovered = [v for v in views if any(set(t) <= v for t in tris)]
    while uncovered:
        best = max(order, key=lambda t: sum(set(t) <= v for v in uncovered))
        chosen.append(best)
        uncovered = [v for v in uncovered if not set(best) <= v]
    return chosen


def _make_table(rows: list[tuple[float, ...]]) -> TriangleTable:
    tab = np.array(rows, dtype=np.float64).reshape(-1, 7)
    tab = tab[np.argsort(tab[:, 4], kind="stable")]
    out = TriangleTable(
        tab[:, 0].astype(np.intp),
        tab[:, 1:4].astype(np.intp),
        tab[:, 4:7],
        np.ascontiguousarray(tab[:, 4]),
    )
    for a in out:
        a.flags.writeable = False
    return out


def triangle_tables(markers: Sequence[MarkerGeometry]) -> tuple[TriangleTable, TriangleTable]:
    """(all, primary) tables of the ordered (all 6 permutations) LED triangles of
    ``markers``; marker ``j`` is the index in ``markers``."""
    triangles = {j: led_triangles(m) for j, m in enumerate(markers)}
    all_sides = np.array(
        [
            sorted(m.distances[list(t)][:, list(t)][[0, 1, 2], [1, 2, 0]])
            for j, m in enumerate(markers)
            for t in triangles[j]
        ]
    ).reshape(-1, 3)
    rows_all: list[tuple[float, ...]] = []
    rows_primary: list[tuple[float, ...]] = []
    for j, m in enumerate(markers):
        D = m.distances
        primary = set(primary_triangles(m, triangles[j], all_sides))
        for tri in triangles[j]:
            for i, k, l in itertools.permutations(tri):
                row = (j, i, k, l, D[i, k], D[k, l], D[l, i])
                rows_all.append(row)
                if tri in primary:
                    rows_primary.append(row)
    return _make_table(rows_all), _make_table(rows_primary)


def seed_tables(markers: Sequence[MarkerGeometry]) -> SeedTables:
    """The :class:`SeedTables` of ``markers`` (built once per marker set).

    Args:
        markers: the marker geometries, at least one.

    Returns:
        The triangle tables, the model segment lengths and the search radius.
    """
    table_all, table_primary = triangle_tables(markers)
    segs = np.concatenate([m.segments() for m in markers])
    segments = np.unique(np.round(segs, 7))
    segments.flags.writeable = False
    radius = float(max(m.extent for m in markers)) + 0.01
    return SeedTables(table_all, table_primary, segments, radius)


# --- per frame -----------------------------------------------------------------------------


def segment_tolerances(
    P: Array,
    D: Array,
    rays: Array,
    var_ray: Array,
    var_lat: Array,
    distance_tol_m: float,
    n_sigma: float,
) -> Array:
    """(K, K) segment-length tolerances [m]: both error ellipsoids projected on the
    segment, ``√(distance_tol_m² + n_sigma²·σ²)``.  ``P`` (K, 3) points [m], ``D`` their
    distances, ``rays`` (K, 3) unit viewing rays, ``var_ray``/``var_lat`` (K,) variances
    [m²] along/across them (:meth:`navigation.markers.identify.config.NoiseModel.sigmas`)."""
    G = P @ rays.T
    g = np.diagonal(G)
    proj = (G.T - G) + (g[None, :] - g[:, None])  # 2 × (p_b − p_a)·mean ray
    Dn = D.copy()
    np.fill_diagonal(Dn, 1.0)
    c2 = np.square(proj / Dn) * 0.25
    np.minimum(c2, 1.0, out=c2)
    vr = var_ray[:, None] + var_ray[None, :]
    vl = var_lat[:, None] + var_lat[None, :]
    return np.sqrt(distance_tol_m**2 + n_sigma**2 * (vl + (vr - vl) * c2))


def detected_triangles(
    D: Array, tol: Array, near: Array, segments: Array
) -> DetectedTriangles | None:
    """Triangles (a < b < c) of points within ``near`` whose three sides all match some
    model segment (``segments``: sorted unique lengths [m]) within ``tol``."""
    K = len(D)
    segs = segments
    if len(segs) > 1:
        pos = np.clip(np.searchsorted(segs, D), 1, len(segs) - 1)
        gap = np.minimum(np.abs(D - segs[pos - 1]), np.abs(D - segs[pos]))
    else:
        gap = np.abs(D - segs[0])
    compat = near & (gap <= tol)
    np.fill_diagonal(compat, False)
    ea, eb = np.nonzero(np.triu(compat, 1))
    if len(ea) == 0:
        return None
    third = compat[ea] & compat[eb]
    third &= np.arange(K)[None, :] > eb[:, None]
    te, tc = np.nonzero(third)
    if len(te) == 0:
        return None
    ta, tb = ea[te], eb[te]
    abc = np.stack([ta, tb, tc], axis=1)
    sides = np.stack([D[ta, tb], D[tb, tc], D[tc, ta]], axis=1)
    tols = np.stack([tol[ta, tb], tol[tb, tc], tol[tc, ta]], axis=1)
    return DetectedTriangles(abc, sides, tols)


def lookup_seeds(
    tri: DetectedTriangles, table: TriangleTable, markers: Array | None = None
) -> tuple[Array, Array, Array] | None:
    """Seeds: (marker (S,), model LEDs (S,3), points (S,3)) of congruent triangle pairs,
    only of the markers where ``markers`` (J,) is true when given; None if there are none."""
    if len(tri.abc) == 0 or len(table.j) == 0:
        return None
    s0, t0 = tri.s[:, 0], tri.tol[:, 0]
    lo = np.searchsorted(table.s0, s0 - t0, side="left")
    hi = np.searchsorted(table.s0, s0 + t0, side="right")
    cnt = hi - lo
    total = int(cnt.sum())
    if total == 0:
        return None
    rep = np.repeat(np.arange(len(s0)), cnt)
    row = np.arange(total) + np.repeat(lo - (np.cumsum(cnt) - cnt), cnt)
    ok = np.all(np.abs(table.s[row, 1:] - tri.s[rep, 1:]) <= tri.tol[rep, 1:], axis=1)
    if markers is not None:
        ok &= markers[table.j[row]]
    if not ok.any():
        return None
    rep, row = rep[ok], row[ok]
    return table.j[row], table.ikl[row], tri.abc[rep]


def neighbours(near: Array, K: int) -> Array:
    """(K, Nb) indices of the points where ``near`` (K, K) is true for each point, padded
    with the sentinel K."""
    r, c = np.nonzero(near)
    counts = np.bincount(r, minlength=K)
    start = np.cumsum(counts) - counts
    out = np.full((K, int(counts.max())), K, dtype=np.intp)
    out[r, np.arange(len(r)) - start[r]] = c
    return out


def extend_seeds(
    Dx: Array,
    Tx: Array,
    NB: Array,
    sj: Array,
    sikl: Array,
    sabc: Array,
    K: int,
    dist: Array,
    valid: Array,
) -> tuple[Array, Array, Array]:
    """Grow each seed to all LEDs of its marker by distances, then dedupe.

    ``Dx``/``Tx``: (K+1, K+1) distances/tolerances [m] with a sentinel row K; ``NB``
    (K, Nb) neighbours (:func:`neighbours`); ``sj, sikl, sabc``: the seeds
    (:func:`lookup_seeds`); ``dist`` (J, n_max, n_max) model LED distances [m] and
    ``valid`` (J, n_max) the LEDs that exist.  Returns marker (H,), correspondence
    (H, n_max) (point index or −1) and the seed's anchor point (H,).
    """
    n_max = dist.shape[1]
    cand = NB[sabc[:, 0]]  # (S, Nb)
    err = np.zeros((len(sj), n_max, cand.shape[1]))
    good = np.ones(err.shape, dtype=bool)
    for q in range(3):
        pts = sabc[:, q : q + 1]
        e = np.abs(Dx[pts, cand][:, None, :] - dist[sj, sikl[:, q]][:, :, None])
        e /= Tx[pts, cand][:, None, :]
        err += e
        good &= e <= 1.0
    err[~good] = np.inf
    best = err.argmin(axis=2)
    rows = np.arange(len(sj))[:, None]
    bestval = err[rows, np.arange(n_max)[None, :], best]
    pick = cand[rows, best]
    corr = np.where(np.isfinite(bestval) & valid[sj] & (pick < K), pick, -1)
    corr = resolve_duplicates(corr, bestval)
    first = unique_rows(sj, corr, K)
    return sj[first], corr[first], sabc[first, 0]


# --- correspondence hygiene ----------------------------------------------------------------


def resolve_duplicates(corr: Array, cost: Array) -> Array:
    """Where two LEDs of a row of ``corr`` (H, n) took the same point, keep the one of
    lower ``cost`` (H, n) and set the others to −1 (ties: the lower LED index)."""
    srt = np.sort(corr, axis=1)
    dup_rows = np.nonzero(np.any((srt[:, 1:] == srt[:, :-1]) & (srt[:, 1:] >= 0), axis=1))[0]
    if len(dup_rows) == 0:
        return corr
    corr = corr.copy()
    for r in dup_rows:
        seen: dict[int, int] = {}
        for i in np.argsort(cost[r], kind="stable"):
            p = int(corr[r, i])
            if p < 0:
                continue
            if p in seen:
                corr[r, i] = -1
            else:
                seen[p] = int(i)
    return corr


def unique_rows(j: Array, corr: Array, K: int) -> Array:
    """Sorted indices of the first occurrence of each distinct (marker ``j`` (H,),
    correspondence ``corr`` (H, n) with entries in −1..K) row."""
    base = K + 2
    n = corr.shape[1]
    if (int(j.max()) + 1) * float(base) ** n < 2.0**62:
        key = j.astype(np.int64)
        for c in range(n):
            key = key * base + (corr[:, c] + 1)
        _, first = np.unique(key, return_index=True)
    else:
        _, first = np.unique(np.column_stack([j, corr]), axis=0, return_index=True)
    return np.sort(first)


__all__ = [
    "FAR_M",
    "DetectedTriangles",
    "SeedTables",
    "TriangleTable",
    "detected_triangles",
    "extend_seeds",
    "led_triangles",
    "lookup_seeds",
    "neighbours",
    "primary_triangles",
    "resolve_duplicates",
    "seed_tables",
    "segment_tolerances",
    "triangle_tables",
    "unique_rows",
]
