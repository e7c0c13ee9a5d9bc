import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from navigation.markers.rigid import rigid_fit
from planning import se3
from planning.errors import GeometryError, ShapeError


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(3, 12))
def test_recovers_known_transform(seed, n):
    rng = np.random.default_rng(seed)
    T = se3.random_transform(rng, max_translation=0.3)
    pb = rng.normal(scale=0.05, size=(n, 3))
    fit = rigid_fit(se3.apply(T, pb), pb)
    np.testing.assert_allclose(fit.T_a_b, T, atol=1e-9)
    assert fit.rms < 1e-9


def test_planar_points_no_reflection():
    rng = np.random.default_rng(1)
    pb = np.c_[rng.normal(size=(5, 2)) * 0.02, np.zeros(5)]
    T = se3.random_transform(rng)
    fit = rigid_fit(se3.apply(T, pb), pb)
    assert np.linalg.det(fit.T_a_b[:3, :3]) == pytest.approx(1.0)
    np.testing.assert_allclose(fit.T_a_b, T, atol=1e-9)


def test_reflection_guard_on_mirrored_data():
    rng = np.random.default_rng(2)
    pb = rng.normal(size=(6, 3))
    pa = pb * [1, 1, -1]
    fit = rigid_fit(pa, pb)
    assert np.linalg.det(fit.T_a_b[:3, :3]) == pytest.approx(1.0)
    assert fit.rms > 0.1


def test_errors():
    with pytest.raises(GeometryError, match="at least 3"):
        rigid_fit(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ShapeError, match="points_b"):
        rigid_fit(np.zeros((4, 3)), np.zeros((3, 3)))
    line = np.outer(np.arange(5.0), [1, 0, 0])
    with pytest.raises(GeometryError, match="condition"):
        rigid_fit(line, line)
