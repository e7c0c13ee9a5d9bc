"""α-β pose filter and static pose mean: known answers, noise reduction, manoeuvres."""

import math

import numpy as np
import pytest

from navigation.tracking.pose_filter import PoseFilter, StaticPoseMean, benedict_bordner, exp3, log3
from planning import se3
from planning.errors import InputError


def test_exp_log_inverse():
    rng = np.random.default_rng(0)
    for _ in range(20):
        axis = rng.normal(size=3)
        w = axis / np.linalg.norm(axis) * rng.uniform(0, 3.0)  # angles below π
        assert np.allclose(log3(exp3(w)), w, atol=1e-9)
        assert np.allclose(exp3(w), se3.from_rotvec(w)[:3, :3], atol=1e-12)
    assert np.allclose(exp3(np.zeros(3)), np.eye(3))


def test_benedict_bordner():
    assert benedict_bordner(0.1) == pytest.approx(0.01 / 1.9)


def test_constant_velocity_motion_is_tracked_without_lag():
    f = PoseFilter(0.2, 0.05, point=(0.01, 0.0, 0.0))
    v, w = np.array([1e-3, -2e-3, 0.5e-3]), np.array([0.0, 0.02, 0.01])
    for k in range(600):
        t = k / 60
        f.update(se3.from_rotvec(w * t, v * t), t)
    t_next = 600 / 60 + 0.02
    T = f.predict(t_next)
    truth = se3.from_rotvec(w * t_next, v * t_next)
    assert np.linalg.norm(T[:3, 3] - truth[:3, 3]) < 1e-6
    assert se3.rotation_distance(T, truth) < 1e-5
    _, ww = f.twist()
    assert np.allclose(ww, w, atol=1e-4)


def test_noise_is_reduced_more_along_the_ray():
    rng = np.random.default_rng(1)
    ray = np.array([0.0, 0.0, 1.0])
    f = PoseFilter(0.3, 0.01, alpha_ray=0.05)
    errs = []
    for k in range(2000):
        noise = rng.normal(size=3) * 1e-4
        f.update(se3.make_transform(None, noise), k / 60, ray=ray)
        if k > 500:
            errs.append(f.c)
    errs = np.array(errs)
    sd = errs.std(axis=0)
    assert sd[2] < 0.3 * 1e-4  # along the ray: α = 0.05
    assert sd[0] > sd[2] * 1.5  # across: the larger gain passes more noise


def test_a_jerk_is_flagged_and_followed():
    rng = np.random.default_rng(2)
    sig = (2e-5, 2e-4)
    ray = np.array([0.0, 0.0, 1.0])
    f = PoseFilter(0.1, 0.01, maneuver_threshold=4.0, maneuver_alpha=0.6, alpha_ray=0.05)
    for k in range(400):
        t = k / 60
        jump = 1e-3 if t > 5.0 else 0.0
        p = np.array([jump, 0.0, 0.0]) + rng.normal(size=3) * [2e-5, 2e-5, 2e-4]
        f.update(se3.make_transform(None, p), t, ray=ray, sigma=sig)
        if k == 299:
            assert f.maneuvers == 0  # no false alarm in 5 s of noise
    assert f.maneuvers >= 1
    assert abs(f.c[0] - 1e-3) < 5e-5  # caught up within the remaining 1.6 s


def test_gap_restarts_and_bad_gains():
    f = PoseFilter(max_gap=0.2)
    f.update(se3.make_transform(None, (0.0, 0.0, 0.0)), 0.0)
    f.update(se3.make_transform(None, (0.01, 0.0, 0.0)), 1.0)
    assert f.n == 1 and np.allclose(f.c, (0.01, 0.0, 0.0))
    with pytest.raises(InputError, match="alpha_translation"):
        PoseFilter(alpha_translation=0.0)
    with pytest.raises(InputError, match="maneuver_threshold"):
        PoseFilter(maneuver_threshold=-1.0)


def test_static_mean_with_prior_and_fading():
    prior = se3.from_rotvec((0.0, 0.0, 0.1), (1.0, 0.0, 0.0))
    m = StaticPoseMean(math.inf, prior, prior_weight=1.0)
    target = se3.from_rotvec((0.0, 0.0, 0.2), (2.0, 0.0, 0.0))
    for k in range(60):
        m.update(target, k / 60, 1 / 60)
    # equal weights: halfway
    assert m.value[0, 3] == pytest.approx(1.5)
    fading = StaticPoseMean(0.1, prior, prior_weight=1.0)
    for k in range(120):
        fading.update(target, k / 60, 1 / 60)
    assert fading.value[0, 3] == pytest.approx(2.0, abs=1e-3)
    with pytest.raises(InputError, match="tau"):
        StaticPoseMean(0.0)


def _kalata_ratio(a: float) -> float:
    """Steady-state position variance ratio of an α-β filter (Kalata 1984)."""
    b = benedict_bordner(a)
    return (2 * a * a + 2 * b - 3 * a * b) / (a * (4 - 2 * a - b))


def test_variance_ratio_reaches_kalatas_steady_state():
    f = PoseFilter(alpha_translation=0.2, alpha_rotation=0.05, alpha_ray=0.1)
    for k in range(3000):
        f.update(np.eye(4), k / 48.0)
    r = f.variance_ratio()
    assert r.lateral == pytest.approx(_kalata_ratio(0.2), rel=1e-6)
    assert r.ray == pytest.approx(_kalata_ratio(0.1), rel=1e-6)
    assert r.rotation == pytest.approx(_kalata_ratio(0.05), rel=1e-6)
    # extrapolating adds the rate's variance
    assert f.variance_ratio(f.t + 0.1).lateral > r.lateral


def test_variance_ratio_matches_monte_carlo_from_the_start():
    """200 seeded runs of a still pose with white noise: the empirical variance of the
    filtered position after 5 and 60 frames (growing-memory gains, then steady ones)."""
    s = 1e-3
    ests = {5: [], 60: []}
    ratios = {}
    for seed in range(400):
        rng = np.random.default_rng(seed)
        f = PoseFilter(alpha_translation=0.1)
        for k in range(61):
            T = np.eye(4)
            T[:3, 3] = rng.normal(size=3) * s
            f.update(T, k / 48.0)
            if k in ests:
                ests[k].append(f.predict(f.t)[:3, 3])
                ratios[k] = f.variance_ratio().lateral
    for k, e in ests.items():
        var = np.var(np.asarray(e), axis=0).mean()
        assert var / s**2 == pytest.approx(ratios[k], rel=0.15), k
    assert PoseFilter().variance_ratio().lateral == np.inf
