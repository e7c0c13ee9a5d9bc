"""Seeds of the identification (navigation.markers.identify.seeds): model triangle tables, the
frame's congruent triangles, their lookup and extension to whole markers."""

import itertools

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from navigation.markers.geometry import MarkerGeometry, default_marker, default_markers
from navigation.markers.identify.seeds import (
    FAR_M,
    detected_triangles,
    extend_seeds,
    led_triangles,
    lookup_seeds,
    neighbours,
    primary_triangles,
    resolve_duplicates,
    segment_tolerances,
    triangle_tables,
    unique_rows,
)
from navigation.sim.bench_tracking import benchmark_designs
from planning import se3

FACE = se3.make_transform(np.diag([1.0, -1.0, -1.0]), (0.01, 0.02, 0.5))


def test_led_triangles_skip_collinear_leds():
    leds = np.array([[0, 0, 0], [0.02, 0, 0], [0.04, 0, 0], [0.02, 0.03, 0]])
    m = MarkerGeometry("line3", leds - leds.mean(axis=0), np.array([0, 0, 1.0]))
    assert led_triangles(m) == [(0, 1, 3), (0, 2, 3), (1, 2, 3)]


@pytest.mark.parametrize("markers", [default_markers(), benchmark_designs(4)])
def test_primary_triangles_cover_every_view(markers):
    """Every view of ≥ max(min(4, n), n − 2) LEDs with a proper triangle contains a
    primary triangle (what stage A relies on), with fewer triangles than all of them."""
    tris = {m.name: led_triangles(m) for m in markers}
    all_sides = np.array(
        [
            np.sort(cdist(m.leds[list(t)], m.leds[list(t)])[[0, 1, 2], [1, 2, 0]])
            for m in markers
            for t in tris[m.name]
        ]
    )
    for m in markers:
        prim = primary_triangles(m, tris[m.name], all_sides)
        assert set(prim) <= set(tris[m.name])
        size = max(min(4, m.n_leds), m.n_leds - 2)
        for view in itertools.combinations(range(m.n_leds), size):
            if any(set(t) <= set(view) for t in tris[m.name]):
                assert any(set(t) <= set(view) for t in prim), (m.name, view)
    table_all, table_primary = triangle_tables(markers)
    n_all = sum(6 * len(t) for t in tris.values())
    assert len(table_all.j) == n_all and len(table_primary.j) < n_all
    assert np.all(np.diff(table_all.s0) >= 0)
    for tab in (table_all, table_primary):  # each row's sides are its LEDs' distances
        for j, (i, k, l), s in zip(tab.j, tab.ikl, tab.s):
            D = markers[j].distances
            np.testing.assert_allclose(s, [D[i, k], D[k, l], D[l, i]])


def test_segment_tolerances_follow_the_error_ellipsoids():
    rays = np.tile([0.0, 0.0, 1.0], (3, 1))
    P = np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 0.52], [0.03, 0.0, 0.5]])
    var_ray, var_lat = np.full(3, 4e-8), np.full(3, 1e-9)
    tol = segment_tolerances(P, cdist(P, P), rays, var_ray, var_lat, 1e-3, 4.0)
    # along the ray: the ray variances; across it: the lateral ones
    assert tol[0, 1] == pytest.approx(np.sqrt(1e-6 + 16 * 8e-8))
    assert tol[0, 2] == pytest.approx(np.sqrt(1e-6 + 16 * 2e-9))
    np.testing.assert_allclose(tol, tol.T)


def test_seeds_of_an_exact_marker_grow_to_the_identity():
    """The T's LEDs in a frame (in LED order, plus two strays): the seeds from its
    triangles, extended, include the full LED → point identity."""
    markers = default_markers()
    j = [m.name for m in markers].index("T")
    T = default_marker("T")
    P = np.vstack([se3.apply(FACE, T.leds), [[0.2, 0.0, 0.6], [-0.1, 0.1, 0.55]]])
    K = len(P)
    table_all, _ = triangle_tables(markers)
    D = cdist(P, P)
    tol = np.full((K, K), 1e-4)
    near = D <= max(m.extent for m in markers) + 0.01
    segs = np.unique(np.round(np.concatenate([m.segments() for m in markers]), 7))
    tri = detected_triangles(D, tol, near, segs)
    assert tri is not None and np.all(tri.abc < 5)  # no triangle uses a stray
    assert np.all(tri.abc[:, 0] < tri.abc[:, 1]) and np.all(tri.abc[:, 1] < tri.abc[:, 2])
    seeds = lookup_seeds(tri, table_all)
    assert seeds is not None
    only_T = np.zeros(len(markers), dtype=bool)
    only_T[j] = True
    sj, _, _ = lookup_seeds(tri, table_all, only_T)
    assert np.all(sj == j)
    n_max = max(m.n_leds for m in markers)
    dist = np.full((len(markers), n_max, n_max), FAR_M)
    valid = np.zeros((len(markers), n_max), dtype=bool)
    for i, m in enumerate(markers):
        dist[i, : m.n_leds, : m.n_leds] = m.distances
        valid[i, : m.n_leds] = True
    Dx = np.full((K + 1, K + 1), FAR_M)
    Dx[:K, :K] = D
    Tx = np.ones((K + 1, K + 1))
    Tx[:K, :K] = tol
    NB = neighbours(near, K)
    hj, corr, anchor = extend_seeds(Dx, Tx, NB, *seeds, K, dist, valid)
    rows = {(int(a), *c) for a, c in zip(hj, corr.tolist())}
    assert (j, 0, 1, 2, 3, 4) in rows
    assert len(rows) == len(hj)  # deduplicated
    assert np.all(corr < 5) and np.all(anchor < 5)  # never a stray


def test_neighbours_padded_with_the_sentinel():
    near = np.array([[1, 1, 0], [1, 1, 1], [0, 1, 1]], dtype=bool)
    np.testing.assert_array_equal(neighbours(near, 3), [[0, 1, 3], [0, 1, 2], [1, 2, 3]])


def test_resolve_duplicates_keeps_the_cheaper_led():
    corr = np.array([[3, 3, 5, -1], [0, 1, 2, 3]])
    cost = np.array([[0.5, 0.2, 0.1, 0.0], [0.0, 0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(resolve_duplicates(corr, cost), [[-1, 3, 5, -1], [0, 1, 2, 3]])
    clean = np.array([[0, 1, -1, -1]])
    assert resolve_duplicates(clean, np.zeros((1, 4))) is clean


@pytest.mark.parametrize("K", [8, 2**40])  # packed int64 key / row-wise fallback
def test_unique_rows(K):
    j = np.array([0, 0, 1, 0, 1])
    corr = np.array([[1, 2], [1, 2], [1, 2], [2, 1], [1, 2]])
    np.testing.assert_array_equal(unique_rows(j, corr, K), [0, 2, 3])
