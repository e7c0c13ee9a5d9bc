"""The tracking mode's SVD fit: the identification's batched fit, with the model's side cached."""

import numpy as np
from scipy.spatial.transform import Rotation

from navigation.markers.batch_fit import batch_rigid_fit
from navigation.tracking.window_fit import FitCache, fit


def _problem(seed, J=4, n=5):
    """Seeded markers (J, n, 3), their noisy measured LEDs in ``cam`` and a used mask with
    one LED of two markers dropped."""
    rng = np.random.default_rng(seed)
    model = rng.uniform(-0.03, 0.03, (J, n, 3))
    R = Rotation.random(J, random_state=seed).as_matrix()
    t = rng.uniform(-0.1, 0.1, (J, 3)) + np.array([0.0, 0.0, 0.6])
    meas = model @ R.transpose(0, 2, 1) + t[:, None, :] + rng.normal(0, 1e-4, (J, n, 3))
    used = np.ones((J, n), bool)
    used[1, 2] = used[J - 1, 0] = False
    return model, meas, used


def test_fit_equals_the_identifications_batched_fit():
    """Rotations, translations, residuals (zero on the LEDs not used), RMS, singular values
    and centroids equal :func:`batch_rigid_fit` with the same weights to float rounding."""
    for seed in range(5):
        model, meas, used = _problem(seed)
        got = fit(model, meas, used, FitCache())
        ref = batch_rigid_fit(model, meas, used.astype(np.float64))
        for a, b in zip(got, ref):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        assert np.all(got.residuals[~used] == 0.0)
        np.testing.assert_allclose(got.R @ got.R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), (4, 3, 3)), atol=1e-12)  # fmt: skip
        assert np.all(np.linalg.det(got.R) > 0)


def test_fit_guards_against_a_reflection():
    """Measured points that are the model mirrored (a planar marker seen from behind gives
    such fits): a rotation (det +1) comes out, as the identification's fit gives."""
    model, meas, used = _problem(7, J=3, n=4)
    meas = meas.copy()
    meas[0] = model[0] * [1.0, 1.0, -1.0] + [0.0, 0.0, 0.5]  # a mirror image
    got = fit(model, meas, used, FitCache())
    ref = batch_rigid_fit(model, meas, used.astype(np.float64))
    np.testing.assert_allclose(got.R, ref.R, rtol=0, atol=1e-12)
    assert np.all(np.linalg.det(got.R) > 0)


def test_fit_cache_is_per_set_of_leds_used():
    """The model's side is computed once per mask: the same mask hits the same entry, a
    mask with one more LED dropped gets its own (and its own, correct, fit)."""
    model, meas, used = _problem(3)
    cache = FitCache()
    first = cache.get(model, used)
    assert cache.get(model, used.copy()) is first
    fewer = used.copy()
    fewer[0, 4] = False
    assert cache.get(model, fewer) is not first
    got = fit(model, meas, fewer, cache)
    ref = batch_rigid_fit(model, meas, fewer.astype(np.float64))
    np.testing.assert_allclose(got.t, ref.t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.rms, ref.rms, rtol=0, atol=1e-12)
    # without a cache: the same numbers
    np.testing.assert_allclose(fit(model, meas, fewer).R, got.R, rtol=0, atol=0)
