"""Batched rigid fits (navigation.markers.batch_fit): against the single fit, reflections, fallback."""

import numpy as np
import pytest

import navigation.markers.batch_fit as bf
from navigation.markers.batch_fit import batch_rigid_fit, is_collinear, is_fragile
from navigation.markers.geometry import default_marker
from navigation.markers.rigid import rigid_fit
from planning import se3


def test_batch_fit_equals_rigid_fit():
    rng = np.random.default_rng(0)
    for _ in range(20):
        n = int(rng.integers(3, 9))
        model = rng.normal(scale=0.03, size=(n, 3))
        T = se3.random_transform(rng, max_translation=0.5)
        pts = se3.apply(T, model) + rng.normal(scale=1e-4, size=(n, 3))
        w = np.ones(n)
        w[rng.permutation(n)[: max(0, n - 4)]] = 0  # some rows unused
        ref = rigid_fit(pts[w > 0], model[w > 0])
        got = batch_rigid_fit(model[None], pts[None], w[None])
        Tb = np.eye(4)
        Tb[:3, :3], Tb[:3, 3] = got.R[0], got.t[0]
        np.testing.assert_allclose(Tb, ref.T_a_b, atol=1e-10)
        assert got.rms[0] == pytest.approx(ref.rms, abs=1e-12)


def test_batch_fit_planar_no_reflection():
    m = default_marker("L")
    mirrored = m.leds * [-1, 1, 1]  # the mirror image: a flip, never a reflection
    fit = batch_rigid_fit(m.leds[None], mirrored[None])
    assert np.linalg.det(fit.R[0]) == pytest.approx(1.0)
    assert fit.rms[0] < 1e-12
    assert (fit.R[0] @ [0, 0, 1])[2] == pytest.approx(-1.0)  # the normal flipped


def test_numpy_fallback_gives_the_same_fit(monkeypatch):
    """Without numpy's linalg gufuncs the wrappers give the same decomposition."""
    rng = np.random.default_rng(3)
    model = rng.normal(scale=0.03, size=(6, 5, 3))
    pts = model @ se3.random_transform(rng)[:3, :3].T + rng.normal(scale=1e-4, size=model.shape)
    fast = batch_rigid_fit(model, pts)
    monkeypatch.setattr(bf, "_SVD_F", None)
    monkeypatch.setattr(bf, "_DET", None)
    slow = batch_rigid_fit(model, pts)
    np.testing.assert_allclose(fast.R, slow.R, atol=1e-12)
    np.testing.assert_allclose(fast.rms, slow.rms, atol=1e-15)


def test_collinear_and_fragile():
    L = default_marker("L")
    assert is_collinear(L.leds[:4]) and not is_collinear(L.leds)
    assert is_fragile(L.leds)  # the foot is the only LED off the column
    assert not is_fragile(default_marker("T").leds[[0, 2, 3, 4]])
