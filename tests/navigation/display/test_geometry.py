"""Shapes of the display: hulls, cylinder silhouettes, distances, instrument models."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from navigation.display.geometry import (
    Cylinder,
    InstrumentModel,
    convex_hull_2d,
    cylinder_points,
    in_cylinder,
    perpendicular_basis,
    segments_distance,
)
from navigation.display.projection import FRONT, TOP
from planning import se3
from planning.errors import InputError

MM = 1e-3


def test_hull_of_square_with_interior_points():
    rng = np.random.default_rng(0)
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    pts = np.vstack([square, rng.uniform(0.1, 0.9, (50, 2)), square[:2]])
    hull = convex_hull_2d(pts)
    assert {tuple(p) for p in hull} == {tuple(p) for p in square}
    # counter-clockwise: positive signed area 1
    x, y = hull[:, 0], hull[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) == pytest.approx(1.0)


def test_hull_of_collinear_points_is_the_segment():
    hull = convex_hull_2d([[0, 0], [1, 1], [2, 2], [3, 3]])
    assert len(hull) == 2 and {tuple(p) for p in hull} == {(0.0, 0.0), (3.0, 3.0)}


@given(st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 0.1))
@settings(max_examples=30, deadline=None)
def test_perpendicular_basis_is_right_handed(axis):
    u, v = perpendicular_basis(axis)
    z = np.asarray(axis) / np.linalg.norm(axis)
    np.testing.assert_allclose(np.stack([u, v, z]) @ np.stack([u, v, z]).T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(np.cross(u, v), z, atol=1e-12)


def test_cylinder_silhouette_sizes():
    cyl = Cylinder(np.zeros(3), np.array([0.0, 0.0, -10 * MM]), 2 * MM)
    side = convex_hull_2d(FRONT.project(cylinder_points(cyl, 32)))
    assert np.ptp(side[:, 0]) == pytest.approx(4 * MM, rel=1e-3)  # diameter across
    assert np.ptp(side[:, 1]) == pytest.approx(10 * MM)  # length along
    end_on = convex_hull_2d(TOP.project(cylinder_points(cyl, 32)))
    np.testing.assert_allclose(np.linalg.norm(end_on, axis=1), 2 * MM, rtol=1e-9)


@given(st.integers(0, 10_000))
@settings(max_examples=25, deadline=None)
def test_segment_distance_matches_dense_sampling(seed):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    p = rng.normal(size=(20, 3)) * 2
    t = np.linspace(0, 1, 4001)[:, None]
    dense = np.vstack([ai + t * (bi - ai) for ai, bi in zip(a, b)])
    brute = np.min(np.linalg.norm(p[:, None] - dense[None], axis=2), axis=1)
    d = segments_distance(p, a, b)
    assert np.all(d <= brute + 1e-12) and np.all(brute - d < 2e-3)


def test_in_cylinder_bounds():
    cyl = Cylinder(np.zeros(3), np.array([0.0, 0.0, 10 * MM]), 2 * MM)
    pts = np.array([[0, 0, 5], [1.9, 0, 5], [2.1, 0, 5], [0, 0, -0.1], [0, 0, 10.1], [0, 1.4, 9.9]])
    assert in_cylinder(pts * MM, cyl).tolist() == [True, True, False, False, False, True]


def test_drill_parts_follow_the_tip_frame():
    rng = np.random.default_rng(4)
    T = se3.random_transform(rng, max_translation=0.05)
    model = InstrumentModel()
    bit, head, body = model.drill(T, 3.5 * MM)
    z = T[:3, 2]
    np.testing.assert_allclose(bit.p0, T[:3, 3])
    np.testing.assert_allclose(bit.p1, T[:3, 3] - model.bit_length * z, atol=1e-15)
    assert bit.radius == pytest.approx(1.75 * MM)
    np.testing.assert_allclose(head.p0, bit.p1)
    assert np.linalg.norm(head.p1 - head.p0) == pytest.approx(model.head_height)
    assert np.linalg.norm(body.p1 - body.p0) == pytest.approx(model.body_length)
    stylus = model.digitizer(T)
    np.testing.assert_allclose(stylus.p1, T[:3, 3] - model.stylus_length * z, atol=1e-15)


@pytest.mark.parametrize(
    ("kw", "field"),
    [({"bit_length": 16}, "bit_length"), ({"body_direction": (0, 0, 0)}, "body_direction"),
     ({"stylus_diameter": -1.0}, "stylus_diameter")],
)  # fmt: skip
def test_instrument_bad_sizes(kw, field):
    with pytest.raises(InputError, match=field):
        InstrumentModel(**kw)
