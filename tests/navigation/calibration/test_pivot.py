"""Pivot calibration (paper eq. 3): known answers, seeded noisy simulations, every refusal."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from navigation.calibration.pivot import (
    AlgebraicPivot,
    QualityThresholds,
    RobustPivot,
    SpherePivot,
    Verdict,
    as_pose_stack,
    calibrate_pivot,
    rotation_spread,
    system_condition,
)
from navigation.calibration.pose_stack import POSE_ORTHO_TOL
from navigation.markers.pose import MarkerPose, MarkerStatus
from navigation.sim.pivot import PivotSimulation
from planning import se3
from planning.errors import (
    CalibrationError,
    GeometryError,
    InputError,
    ShapeError,
    TransformError,
    UnitsError,
)


def exact_poses(rng, n, tip, post, max_angle=0.7):
    """Noise-free poses pivoting ``tip`` (marker frame) about ``post`` (cam) [m]."""
    T = np.empty((n, 4, 4))
    for k in range(n):
        R = se3.random_transform(rng, max_angle=max_angle)[:3, :3]
        T[k] = se3.make_transform(R, post - R @ tip)
    return T


def stacked_lstsq(T):
    """Reference: eq. 3 as the stacked 3N×6 system solved by numpy's lstsq."""
    A = np.concatenate([np.c_[Tk[:3, :3], -np.eye(3)] for Tk in T])
    b = -T[:, :3, 3].reshape(-1)
    x = np.linalg.lstsq(A, b, rcond=None)[0]
    return x[:3], x[3:], np.linalg.cond(A)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from(["algebraic", "sphere", "robust"]))
def test_exact_recovery(seed, method):
    rng = np.random.default_rng(seed)
    tip = rng.uniform(-0.15, 0.15, 3)
    post = rng.uniform(-0.1, 0.1, 3) + np.array([0, 0, 0.5])
    T = exact_poses(rng, 20, tip, post)
    res = calibrate_pivot(T, method)
    np.testing.assert_allclose(res.tip_offset, tip, atol=1e-9)
    np.testing.assert_allclose(res.pivot_point, post, atol=1e-9)
    assert res.rms < 1e-9 and res.residuals.max() < 1e-9
    assert res.inliers.all() and res.verdict is Verdict.GOOD


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_fast_path_matches_stacked_system(seed):
    """The Schur-complement solve, closed-form condition and spread equal the textbook forms."""
    rng = np.random.default_rng(seed)
    T = PivotSimulation().poses(15, rng)
    res = AlgebraicPivot().solve(T)
    b_tip, b_post, cond = stacked_lstsq(T)
    np.testing.assert_allclose(res.tip_offset, b_tip, atol=1e-10)
    np.testing.assert_allclose(res.pivot_point, b_post, atol=1e-10)
    assert res.condition == pytest.approx(cond, rel=1e-7)
    assert res.condition == pytest.approx(system_condition(T[:, :3, :3]), rel=1e-7)
    assert res.rotation_spread == pytest.approx(rotation_spread(T[:, :3, :3]), abs=1e-9)
    # spread = largest angle from the chordal mean, checked pose by pose
    mean = se3.orthonormalize(T[:, :3, :3].sum(axis=0))
    worst = max(se3.rotation_distance(mean, Tk) for Tk in T)
    assert res.rotation_spread == pytest.approx(worst, abs=1e-7)
    e = np.linalg.norm(T[:, :3, :3] @ b_tip + T[:, :3, 3] - b_post, axis=1)
    np.testing.assert_allclose(res.residuals, e, atol=1e-12)
    assert res.rms == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-12)


@pytest.mark.parametrize(
    ("method", "n", "tilt_deg"),
    [("algebraic", 200, 40), ("sphere", 60, 35), ("robust", 200, 40), ("sphere", 30, 40)],
)
def test_noisy_simulation_within_0p3_mm(method, n, tilt_deg):
    """LED noise 0.06 mm lateral / 0.26 mm depth (0.1 px at 0.5 m), poses refit by SVD."""
    sim = PivotSimulation(max_tilt=math.radians(tilt_deg))
    for seed in range(4):
        T = sim.poses(n, np.random.default_rng(seed))
        res = calibrate_pivot(T, method)
        assert res.n_poses >= 30 and math.degrees(res.rotation_spread) >= 30
        err = np.linalg.norm(res.tip_offset - sim.tip_offset)
        assert err < 0.3e-3, (seed, err)
        assert np.linalg.norm(res.pivot_point - sim.pivot_point) < 0.3e-3
        assert 0.3e-3 < res.rms < 1.0e-3  # the noise shows; the fit absorbs it
        assert res.verdict is Verdict.GOOD


def test_marker_pose_input():
    sim = PivotSimulation()
    T = sim.poses(40, np.random.default_rng(3))
    poses = [
        MarkerPose("L", MarkerStatus.OK, Tk, 1e-4, (0, 1, 2, 3, 4), 0.02 * k)
        for k, Tk in enumerate(T)
    ]
    a = AlgebraicPivot().solve(poses)
    b = AlgebraicPivot().solve(T)
    np.testing.assert_allclose(a.tip_offset, b.tip_offset, atol=1e-15)
    with pytest.raises(InputError, match=r"T_cam_marker\[2\]: got missing"):
        AlgebraicPivot().solve([*poses[:2], MarkerPose.missing("L"), *poses[3:]])


def _with_outliers(seed, n=200, n_out=30):
    rng = np.random.default_rng(seed)
    sim = PivotSimulation(max_tilt=math.radians(40))
    T = sim.poses(n, rng)
    bad = rng.choice(n, n_out, replace=False)
    # the tip slipped out of the divot by 4–15 mm, or a marker was mis-identified
    shift = rng.normal(size=(n_out, 3))
    shift *= rng.uniform(4e-3, 15e-3, (n_out, 1)) / np.linalg.norm(shift, axis=1, keepdims=True)
    T[bad, :3, 3] += shift
    return sim, T, np.sort(bad)


def test_robust_rejects_injected_outliers():
    for seed in range(3):
        sim, T, bad = _with_outliers(seed)
        res = RobustPivot().solve(T)
        outliers = np.flatnonzero(~res.inliers)
        assert set(bad) <= set(outliers), seed  # every injected outlier rejected
        assert len(outliers) - len(bad) <= 4  # at most a few genuine poses beyond 2 mm
        assert np.linalg.norm(res.tip_offset - sim.tip_offset) < 0.3e-3
        assert res.residuals[bad].min() > res.rms
        plain = AlgebraicPivot().solve(T)
        robust_err = np.linalg.norm(res.tip_offset - sim.tip_offset)
        assert np.linalg.norm(plain.tip_offset - sim.tip_offset) > max(2 * robust_err, 0.4e-3)
        assert plain.verdict is Verdict.POOR and res.verdict is not Verdict.POOR


def test_robust_is_deterministic_per_seed():
    _, T, _ = _with_outliers(7)
    a, b = RobustPivot(seed=5).solve(T), RobustPivot(seed=5).solve(T)
    np.testing.assert_array_equal(a.inliers, b.inliers)
    np.testing.assert_array_equal(a.tip_offset, b.tip_offset)


def test_robust_without_consensus():
    rng = np.random.default_rng(0)
    T = PivotSimulation().poses(40, rng)
    T[:, :3, 3] += rng.normal(scale=0.02, size=(40, 3))  # no common pivot at all
    with pytest.raises(CalibrationError, match=r"consensus: got \d+ of 40 poses within 2 mm"):
        RobustPivot().solve(T)


def test_verdicts():
    sim = PivotSimulation(led_noise=(0.5e-3, 0.5e-3, 2e-3))
    T = sim.poses(60, np.random.default_rng(1))
    assert AlgebraicPivot().solve(T).verdict is Verdict.POOR
    narrow = PivotSimulation(max_tilt=math.radians(20)).poses(200, np.random.default_rng(1))
    res = AlgebraicPivot().solve(narrow)
    assert 15 <= math.degrees(res.rotation_spread) < 25
    assert res.verdict is Verdict.MARGINAL
    strict = AlgebraicPivot(thresholds=QualityThresholds(good_rms=0.1e-3, good_spread=0.0))
    assert strict.solve(sim.poses(60, np.random.default_rng(2))).verdict is Verdict.POOR


def test_tip_transform():
    rng = np.random.default_rng(4)
    tip = np.array([0.0, -0.1, -0.02])
    res = calibrate_pivot(exact_poses(rng, 12, tip, np.array([0, 0, 0.5])))
    np.testing.assert_allclose(res.T_marker_tip()[:3, 3], tip, atol=1e-12)
    T = res.T_marker_tip(axis=[0, -1, 0])
    np.testing.assert_allclose(T[:3, 2], [0, -1, 0], atol=1e-12)
    se3.validate_transform(T)


# --- refusals ----------------------------------------------------------------------------


def test_too_few_poses():
    T = exact_poses(np.random.default_rng(0), 8, np.array([0, 0, 0.1]), np.zeros(3))
    with pytest.raises(
        GeometryError, match=r"got 8 poses, expected at least 10 poses for algebraic"
    ):
        AlgebraicPivot().solve(T)
    assert AlgebraicPivot(min_poses=3).solve(T[:3]).rms < 1e-9
    with pytest.raises(GeometryError, match="at least 6 poses for robust"):
        RobustPivot(min_poses=1).solve(T[:5])
    with pytest.raises(GeometryError, match="at least 4 poses for sphere"):
        SpherePivot(min_poses=1).solve(T[:3])


def test_too_little_rotation_spread():
    rng = np.random.default_rng(0)
    T = exact_poses(rng, 30, np.array([0, 0, 0.1]), np.zeros(3), max_angle=math.radians(8))
    spread = math.degrees(rotation_spread(T[:, :3, :3]))
    with pytest.raises(
        GeometryError, match=rf"rotation spread: got {spread:.2f}°, expected ≥ 15.00°"
    ):
        AlgebraicPivot().solve(T)
    with pytest.raises(GeometryError, match=r"expected ≥ 20.00°"):
        SpherePivot(min_spread=math.radians(20)).solve(T)
    assert AlgebraicPivot(min_spread=math.radians(5)).solve(T).rms < 1e-9


def test_rank_deficient_single_axis():
    """Spinning about one axis only: the tip component along it is unobservable."""
    angles = np.linspace(-0.8, 0.8, 20)
    tip, post = np.array([0.01, 0.02, 0.1]), np.array([0, 0, 0.5])
    T = np.stack(
        [
            se3.from_rotvec([0, 0, a], post - se3.from_rotvec([0, 0, a])[:3, :3] @ tip)
            for a in angles
        ]
    )
    with pytest.raises(
        GeometryError, match=r"condition: got (inf|[\d.e+]+), expected ≤ 100 \(rank-deficient"
    ):
        AlgebraicPivot().solve(T)
    with pytest.raises(GeometryError, match="rank-deficient"):
        RobustPivot().solve(T)


def test_rank_check_on_robust_inliers():
    """Good spread overall, but the consensus set alone turns about one axis."""
    post = np.array([0.0, 0.0, 0.5])
    tip = np.array([0.01, 0.02, 0.1])
    wobble = np.random.default_rng(0).normal(scale=math.radians(0.3), size=(30, 3))
    spin = [se3.from_rotvec([w[0], w[1], a]) for a, w in zip(np.linspace(-0.8, 0.8, 30), wobble)]
    T = [se3.make_transform(S[:3, :3], post - S[:3, :3] @ tip) for S in spin]
    rng = np.random.default_rng(1)
    for _ in range(8):  # a few wild poses with other axes, far from the pivot
        R = se3.random_transform(rng, max_angle=1.0)[:3, :3]
        T.append(se3.make_transform(R, post - R @ tip + rng.normal(scale=0.05, size=3)))
    with pytest.raises(GeometryError, match="rotations of the inliers"):
        RobustPivot().solve(np.stack(T))


def test_bad_poses():
    rng = np.random.default_rng(0)
    T = PivotSimulation().poses(12, rng)
    bad = T.copy()
    bad[3, :3, :3] *= 1.01
    with pytest.raises(TransformError, match=r"T_cam_marker\[3\]: got max\|RᵀR−I\|"):
        AlgebraicPivot().solve(bad)
    bad = T.copy()
    bad[5, :3, :3] = bad[5, :3, :3] @ np.diag([1, 1, -1.0])
    with pytest.raises(TransformError, match=r"T_cam_marker\[5\]: got det\(R\) = −1"):
        AlgebraicPivot().solve(bad)
    bad = T.copy()
    bad[7, 1, 3] = np.nan
    with pytest.raises(TransformError, match=r"T_cam_marker\[7\].*finite"):
        SpherePivot().solve(bad)
    bad = T.copy()
    bad[4, 0, 3] = np.inf
    with pytest.raises(TransformError, match=r"T_cam_marker\[4\].*finite"):
        AlgebraicPivot().solve(bad)
    bad = T.copy()
    bad[2, 3] = [0, 0, 0.1, 1]
    with pytest.raises(TransformError, match=r"T_cam_marker\[2\]\[3\]"):
        RobustPivot().solve(bad)
    with pytest.raises(ShapeError, match=r"shape \(12, 3, 4\)"):
        AlgebraicPivot().solve(T[:, :3])
    with pytest.raises(ShapeError, match="numeric"):
        AlgebraicPivot().solve([["a"] * 4] * 4)
    mm = T.copy()
    mm[:, :3, 3] *= 1000
    with pytest.raises(UnitsError, match="were mm given"):
        AlgebraicPivot().solve(mm)


def test_within_tolerance_poses_take_the_exact_path():
    """Many poses each just inside the tolerance fail the aggregate test but are accepted."""
    T = PivotSimulation().poses(400, np.random.default_rng(0))
    T[:, 3, 3] += 0.9 * POSE_ORTHO_TOL
    assert as_pose_stack(T) is not None
    assert AlgebraicPivot().solve(T).n_poses == 400


def test_bad_options():
    with pytest.raises(
        InputError, match=r"method: got nope, expected algebraic \| sphere \| robust"
    ):
        calibrate_pivot(np.zeros((10, 4, 4)), "nope")
    with pytest.raises(InputError, match="min_spread"):
        AlgebraicPivot(min_spread=-0.1)
    with pytest.raises(InputError, match="max_condition"):
        AlgebraicPivot(max_condition=0.5)
    with pytest.raises(InputError, match="threshold: got 0, expected > 0 m"):
        RobustPivot(threshold=0)
    with pytest.raises(InputError, match="min_inlier_fraction"):
        RobustPivot(min_inlier_fraction=1.5)
    with pytest.raises(InputError, match="confidence"):
        RobustPivot(confidence=1.0)
