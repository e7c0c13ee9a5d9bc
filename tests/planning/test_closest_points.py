import numpy as np
import pytest

from planning.closest_points import segment_polyline, segment_segment


def test_segment_segment_known_answers():
    # skew segments: x-offset 3 between a vertical and a horizontal segment
    cp = segment_segment([0, 0, 0], [0, 0, -10], [3, -10, -5], [3, 10, -5])
    assert cp.distance == pytest.approx(3.0)
    np.testing.assert_allclose(cp.c1, [0, 0, -5])
    np.testing.assert_allclose(cp.c2, [3, 0, -5])
    assert (cp.s, cp.t) == pytest.approx((0.5, 0.5))
    # closest points at end points
    cp = segment_segment([0, 0, 0], [0, 0, -10], [5, 0, -20], [5, 0, -20])
    assert cp.distance == pytest.approx(np.hypot(5, 10))
    # parallel segments
    assert segment_segment([0, 0, 0], [0, 0, 1], [2, 0, -3], [2, 0, 5]).distance == pytest.approx(2)
    # two points
    assert segment_segment([1, 2, 3], [1, 2, 3], [1, 2, 5], [1, 2, 5]).distance == pytest.approx(2)


def test_segment_segment_against_brute_force():
    rng = np.random.default_rng(4)
    s = np.linspace(0, 1, 801)
    for _ in range(30):
        p1, q1, p2, q2 = rng.normal(size=(4, 3))
        cp = segment_segment(p1, q1, p2, q2)
        a = p1 + s[:, None] * (q1 - p1)
        b = p2 + s[:, None] * (q2 - p2)
        brute = np.min(np.linalg.norm(a[:, None] - b[None], axis=2))
        assert cp.distance <= brute + 1e-12
        assert brute - cp.distance < 0.01 * max(np.linalg.norm(q1 - p1), np.linalg.norm(q2 - p2))
        assert np.linalg.norm(cp.c1 - cp.c2) == pytest.approx(cp.distance)


def test_segment_polyline_picks_the_nearest_piece():
    poly = [[-10, 0, -15], [0, 0, -12], [10, 0, -15]]
    cp = segment_polyline([0, 0, 0], [0, 0, -10], poly)
    assert cp.distance == pytest.approx(2.0)
    assert cp.t == pytest.approx(1.0)  # the vertex between segments 0 and 1


# --- clearances against hand-computed geometry ---------------------------------------------
