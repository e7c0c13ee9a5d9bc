"""Reachability check of a planned axis before any motion."""

import math

import numpy as np
import pytest

from planning.errors import ReachabilityError
from planning.se3 import frame_from_z, from_rotvec
from robot.model import RobotModel
from robot.reach import check_reachable
from robot.sim.layout import Q_READY, default_layout


@pytest.fixture
def model():
    """A fresh model per test (its per-tick state is the test's own)."""
    return RobotModel()


def plan(tilt_deg=10.0, entry=(0.004, 0.0, 0.0)):
    z = from_rotvec((math.radians(tilt_deg), 0.0, 0.0))[:3, :3] @ np.array([0.0, 0.0, -1.0])
    return default_layout().T_base_jaw @ frame_from_z(z, entry)


def test_a_plan_on_the_jaw_is_reachable(model):
    T = plan()
    model.update(Q_READY)
    version, tip = model.version, model.p_tip.copy()
    res = check_reachable(model, T, 0.010, Q_READY)
    assert model.version == version  # the caller's model is not written (a fork is)
    np.testing.assert_array_equal(model.p_tip, tip)
    model.update(res.q_final)
    lateral, angle, depth = _dev(T, model)
    assert lateral < 1e-5 and angle < math.radians(0.01)
    assert depth == pytest.approx(0.010 - 2e-4, abs=1e-5)  # at the depth stop
    assert res.min_joint_margin > 0.3 and res.min_sigma > 0.1


def _dev(T, model):
    from robot.target import PathTarget

    return PathTarget(T).deviations(model.p_tip, model.R_tip[:, 2])


def test_a_plan_out_of_reach_is_refused_naming_the_pose(model):
    far = plan()
    far[:3, 3] += (0.6, 0.0, 0.0)  # 1.15 m from the base: beyond the arm's reach
    with pytest.raises(
        ReachabilityError,
        match=r"plan \(pre-entry point\): got entry \(1154\.0.*reachable workspace",
    ):
        check_reachable(model, far, 0.010, Q_READY, max_ticks=1500)


def test_thresholds_refuse_marginal_plans(model):
    with pytest.raises(ReachabilityError, match="singular value"):
        check_reachable(model, plan(), 0.010, Q_READY, min_sigma=0.5)
    with pytest.raises(ReachabilityError, match="of its limit"):
        check_reachable(model, plan(), 0.010, Q_READY, min_joint_margin=1.5)
