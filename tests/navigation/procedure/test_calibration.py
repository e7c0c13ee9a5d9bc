"""Tip calibration as the procedure runs it: pivot attempts with refusal, and the drill axis
from a sleeve spin (known answers, no rendering)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from navigation.procedure.calibration import (
    PivotAttempts,
    all_refused,
    fit_spin_axis,
    pivot_from_dict,
    pivot_result_dict,
)
from navigation.sim.motions import PivotMotion
from navigation.sim.pivot import PivotSimulation
from planning import se3
from planning.errors import CalibrationError, GeometryError


def test_pivot_retry_policy_with_a_slipping_tip() -> None:
    """A tip that leaves the divot: the robust solver rejects those poses; the algebraic
    one is dragged off (or refused as poor)."""
    sim = PivotSimulation(max_tilt=math.radians(30.0))
    b = sim.tip_offset
    T0 = se3.make_transform(
        np.diag([1.0, -1.0, -1.0]), sim.pivot_point - np.diag([1.0, -1.0, -1.0]) @ b
    )
    rng = np.random.default_rng(0)
    calls: list[float] = []

    def track(motion: PivotMotion):
        calls.append(motion.spread)
        poses = np.stack([motion.pose(T0, b, t) for t in np.linspace(0, motion.duration, 120)])
        noise = rng.normal(scale=0.05e-3, size=(len(poses), 3))
        poses[:, :3, 3] += noise
        return poses

    slip = PivotMotion(spread=math.radians(32.0), slip=4e-3)
    robust = PivotAttempts("T", "robust", seed=1)
    r = robust.attempt(track(slip), slip.spread)
    assert np.linalg.norm(r.tip_offset - b) < 0.3e-3
    assert r.n_inliers < r.n_poses  # the slipped poses are out
    assert robust.attempts[0].outcome in ("good", "marginal")
    assert robust.attempts[0].to_dict()["spread_target_deg"] == 32.0
    alg = PivotAttempts("T", "algebraic").attempt(track(slip))
    assert np.linalg.norm(alg.tip_offset - b) > np.linalg.norm(r.tip_offset - b)
    # too little spread every time: refused, then named when the attempts run out
    narrow = PivotMotion(spread=math.radians(5.0))
    few = PivotAttempts("T", max_attempts=2)
    assert few.attempt(track(narrow)) is None and few.attempts[0].outcome == "refused"
    assert "rotation spread" in few.attempts[0].reason
    with pytest.raises(CalibrationError, match="T tip calibration: got 2 attempts refused"):
        few.attempt(track(narrow))
    assert str(all_refused("T", [])) == (
        "T tip calibration: got 0 attempts refused (last: no attempt), "
        "expected a good or marginal pivot calibration"
    )
    # the stored result reads back
    d = pivot_result_dict(r, robust.attempts)
    back = pivot_from_dict(d)
    assert np.allclose(back.tip_offset, r.tip_offset) and back.verdict is r.verdict
    assert back.n_inliers == r.n_inliers


def test_fit_spin_axis_known_axis() -> None:
    rng = np.random.default_rng(4)
    u_m = np.array([0.2, -0.6, 0.77])
    u_m /= np.linalg.norm(u_m)
    tip = 0.08 * u_m + np.array([0.0, 0.03, 0.0])
    R0 = se3.random_transform(rng)[:3, :3]
    poses = []
    for th in np.linspace(-0.7, 0.7, 40):
        R = (
            R0
            @ se3.from_rotvec(u_m * th)[:3, :3]
            @ se3.from_rotvec(rng.normal(size=3) * 1e-3)[:3, :3]
        )
        poses.append(se3.make_transform(R, rng.normal(size=3) * 0.01))
    fit = fit_spin_axis(np.stack(poses), tip)
    assert math.degrees(se3.angle_between(fit.axis, u_m)) < 0.2
    assert fit.range == pytest.approx(1.4, abs=0.01)
    flipped = fit_spin_axis(np.stack(poses), -tip)  # the sign follows the tip side
    assert np.dot(flipped.axis, u_m) < 0
    with pytest.raises(GeometryError, match="sleeve spin range: got"):
        fit_spin_axis(np.stack(poses[18:22] * 2), tip)
    with pytest.raises(GeometryError, match="sleeve spin poses: got 3 poses"):
        fit_spin_axis(np.stack(poses[:3]), tip)
