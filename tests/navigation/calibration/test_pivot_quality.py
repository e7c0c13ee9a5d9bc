"""Pivot-calibration quality figures, verdict rules and input checks (paper eq. 3)."""

import math

import numpy as np
import pytest

from navigation.calibration.pivot_quality import (
    PoseMoments,
    QualityThresholds,
    Verdict,
    pose_rows,
    rotation_spread,
    system_condition,
    tip_residuals,
)
from navigation.calibration.pose_stack import POSE_ORTHO_TOL
from navigation.sim.pivot import PivotSimulation
from planning import se3
from planning.errors import GeometryError, UnitsError


@pytest.mark.parametrize("seed", range(4))
def test_figures_match_their_definitions(seed):
    rng = np.random.default_rng(seed)
    T = np.stack([se3.random_transform(rng, max_angle=0.6) for _ in range(15)])
    R = T[:, :3, :3]
    A = np.zeros((3 * len(T), 6))
    for k, Rk in enumerate(R):
        A[3 * k : 3 * k + 3] = np.c_[Rk, -np.eye(3)]
    assert system_condition(R) == pytest.approx(np.linalg.cond(A), rel=1e-9)
    mean = se3.orthonormalize(R.sum(axis=0))
    worst = max(se3.rotation_angle(mean.T @ Rk) for Rk in R)
    assert rotation_spread(R) == pytest.approx(worst, abs=1e-9)
    mom = PoseMoments(T.reshape(len(T), 16))
    assert mom.condition == pytest.approx(system_condition(R), rel=1e-7)
    assert mom.spread == pytest.approx(rotation_spread(R), abs=1e-9)
    b_tip, b_post = np.array([0.0, 0.0, 0.1]), np.array([0.0, 0.0, 0.5])
    expect = np.linalg.norm(R @ b_tip + T[:, :3, 3] - b_post, axis=1)
    np.testing.assert_allclose(tip_residuals(T.reshape(-1, 16), b_tip, b_post), expect)


def test_verdict_rules():
    th = QualityThresholds()
    good = math.radians(30)
    assert th.verdict(0.5e-3, good, 1.0) is Verdict.GOOD
    assert th.verdict(1.5e-3, good, 1.0) is Verdict.MARGINAL
    assert th.verdict(0.5e-3, math.radians(20), 1.0) is Verdict.MARGINAL
    assert th.verdict(0.5e-3, good, 0.7) is Verdict.MARGINAL
    assert th.verdict(2.5e-3, good, 1.0) is Verdict.POOR


def test_pose_rows_checks():
    T = PivotSimulation().poses(12, np.random.default_rng(0))
    X, mom = pose_rows(T, min_poses=10, method="algebraic", ortho_tol=POSE_ORTHO_TOL)
    assert X.shape == (12, 16) and mom.rms_translation < 1.0
    with pytest.raises(GeometryError, match="at least 20 poses for sphere pivot"):
        pose_rows(T, min_poses=20, method="sphere", ortho_tol=POSE_ORTHO_TOL)
    mm = T.copy()
    mm[:, :3, 3] *= 1000
    with pytest.raises(UnitsError, match="were mm given"):
        pose_rows(mm, min_poses=10, method="algebraic", ortho_tol=POSE_ORTHO_TOL)
