"""The singularity guard: σ of the drill task's Jacobian each tick; slows, then holds,
within the acceleration limits; inactive (the QP unchanged) away from a singularity."""

import math

import numpy as np
import pytest

from planning.errors import InputError
from robot.controller import QPController, make_drill_qp
from robot.limits import SingularityGuard, task_sigma
from robot.limits.singularity import lipschitz_bound
from robot.model import RobotModel
from robot.sim.layout import Q_READY

DT = 1e-3


def _far_target(model):
    """A drill axis 0.5 m further out than the arm's tip at Q_READY: the arm stretches."""
    model.update(Q_READY)
    T = np.array(model.T_base_tip)
    d = T[:3, 3].copy()
    d[2] = 0.0
    T[:3, 3] += 0.5 * d / np.linalg.norm(d)
    return T


def _stretch(guard_limits, ticks=6000):
    """Drive toward the far target; (min σ, last |dq|, peak |Δdq|/(a_max dt), controller)."""
    model = RobotModel()
    qp = make_drill_qp(model, 0.01, Q_READY, T_base_path=_far_target(model),
                       singularity_guard=False)  # fmt: skip
    qp.target.set(depth_ref=0.0, depth_rate=0.0)
    ctrl = QPController(model, qp.controller.tasks, [*qp.controller.limits, *guard_limits(model)])
    q, dq = Q_READY.copy(), np.zeros(model.nv)
    model.update(q)
    s_min, peak = math.inf, 0.0
    for _ in range(ticks):
        res = ctrl.solve(model, dq)
        peak = max(peak, float(np.max(np.abs(res.dq - dq) / (model.a_max * DT))))
        dq = res.dq
        q = model.integrate(q, dq, DT)
        model.update(q)
        s_min = min(s_min, task_sigma(model))
    return s_min, float(np.max(np.abs(dq))), peak, ctrl


def test_task_sigma_is_the_smallest_singular_value_and_the_fast_bound_is_below_it():
    model = RobotModel()
    rng = np.random.default_rng(4)
    for _ in range(50):
        model.update(model.random_configuration(rng))
        R, J = model.R_tip, model.J_tip
        A = np.vstack([J[:3], R[:, 0] @ J[3:], R[:, 1] @ J[3:]])
        exact = np.linalg.svd(A, compute_uv=False)[-1]
        assert task_sigma(model) == pytest.approx(exact, rel=1e-9)
        bound = task_sigma(model, above=1e-9)  # the fast path's lower bound
        assert exact / math.sqrt(5.0) * (1 - 1e-9) <= bound <= exact * (1 + 1e-9)
        assert task_sigma(model, above=10.0) == pytest.approx(exact, rel=1e-9)  # exact below


def _task_jacobian(model):
    R, J = model.R_tip, model.J_tip
    return np.vstack([J[:3], R[:, 0] @ J[3:], R[:, 1] @ J[3:]])


def test_the_task_jacobian_is_lipschitz_with_the_stated_bound():
    """``‖A(q') − A(q)‖₂ ≤ L ‖q' − q‖₁`` (what lets the guard skip exact evaluations)."""
    model = RobotModel()
    L = lipschitz_bound(model)
    rng = np.random.default_rng(5)
    worst = 0.0
    for _ in range(200):
        q = model.random_configuration(rng)
        dq = rng.normal(size=model.nv) * rng.choice([1e-3, 1e-2, 0.1])
        model.update(q)
        A = _task_jacobian(model)
        model.update(q + dq)
        worst = max(worst, np.linalg.norm(_task_jacobian(model) - A, 2) / np.abs(dq).sum())
    assert worst < L  # (a bound, not tight: worst ≈ L/10)


def test_skipped_ticks_report_a_lower_bound_of_sigma():
    model = RobotModel()
    guard = SingularityGuard(model)
    rng = np.random.default_rng(6)
    q = Q_READY.copy()
    for _ in range(400):
        q = np.clip(q + rng.normal(size=7) * 2e-4, model.q_min, model.q_max)  # ~0.2 rad/s
        model.update(q)
        guard.upper(model, DT)
        assert guard.sigma <= task_sigma(model) * (1 + 1e-12)
        assert guard.sigma >= guard.sigma_slow and guard.speed_scale == 1.0
    assert 1 <= guard.evaluations < 100  # most ticks skipped the exact σ (400 ticks)


def test_the_guard_leaves_the_qp_unchanged_away_from_a_singularity():
    a, b = RobotModel(), RobotModel()
    T = _far_target(a)
    qa = make_drill_qp(a, 0.01, Q_READY, T_base_path=T)
    qb = make_drill_qp(b, 0.01, Q_READY, T_base_path=T, singularity_guard=False)
    q, dq_a, dq_b = Q_READY.copy(), np.zeros(7), np.zeros(7)
    for _ in range(200):
        a.update(q)
        b.update(q)
        dq_a, dq_b = qa.controller.solve(a, dq_a).dq, qb.controller.solve(b, dq_b).dq
        np.testing.assert_array_equal(dq_a, dq_b)
        q = a.integrate(q, dq_a, DT)
    assert qa.guard.speed_scale == 1.0 and qa.guard.sigma > qa.guard.sigma_slow


def test_the_guard_slows_and_holds_the_arm_before_sigma_drops_past_the_hold_level():
    """Stretching toward an unreachable axis lowers σ (0.185 without the guard); a guard set
    to slow below 0.25 and hold at 0.22 stops the arm above 0.22, braking within the
    acceleration limits."""
    s_free, _, _, _ = _stretch(lambda m: [])
    assert s_free < 0.2
    s, speed, peak, ctrl = _stretch(lambda m: [SingularityGuard(m, 0.25, 0.22)])
    guard = ctrl.limits[-1]
    assert s >= 0.22 - 1e-6 and guard.min_sigma >= 0.22 - 1e-6
    assert speed < 1e-6  # held still
    assert guard.slowed_ticks > 100
    assert peak <= 1.0 + 1e-9  # never beyond the acceleration limits


def test_a_start_below_the_hold_level_holds():
    model = RobotModel()
    model.update(Q_READY)
    s = task_sigma(model)
    guard = SingularityGuard(model, sigma_slow=s + 0.1, sigma_hold=s + 0.05)
    qp = make_drill_qp(model, 0.01, Q_READY, T_base_path=_far_target(model),
                       singularity_guard=False)  # fmt: skip
    ctrl = QPController(model, qp.controller.tasks, [*qp.controller.limits, guard])
    model.update(Q_READY)
    res = ctrl.solve(model, np.zeros(model.nv))
    assert res.ok and np.all(res.dq == 0.0) and guard.holding and guard.held_ticks == 1


def test_bad_guard_settings_are_named():
    model = RobotModel()
    with pytest.raises(InputError, match=r"sigma_hold/sigma_slow: got 0.05/0.04"):
        SingularityGuard(model, sigma_slow=0.04, sigma_hold=0.05)
    with pytest.raises(InputError, match=r"SingularityGuard.scale: got 0"):
        SingularityGuard(model, scale=0.0)
