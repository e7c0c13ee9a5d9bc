"""QP limits: their inequalities, and the controller's solution respects them."""

import numpy as np
import pytest

from planning.errors import InputError
from planning.se3 import frame_from_z, from_rotvec
from robot.controller import make_drill_qp
from robot.limits import (
    DepthStopLimit,
    JointAccelerationLimit,
    JointPositionLimit,
    JointVelocityLimit,
)
from robot.model import RobotModel
from robot.sim.layout import Q_READY
from robot.target import PathTarget

DT = 1e-3


@pytest.fixture
def model():
    """A fresh model per test (its per-tick state is the test's own)."""
    return RobotModel()


def test_position_limit(model):
    q = model.neutral() + 0.3
    model.update(q)
    lim = JointPositionLimit(model, gain=0.5)
    lo, hi = lim.bounds(model, DT)
    assert np.allclose(hi, 0.5 * (model.q_max - q) / DT)
    assert np.allclose(lo, 0.5 * (model.q_min - q) / DT)
    G, h = lim.inequalities(model, DT)
    dq = np.zeros(model.nv)
    assert np.all(G @ dq <= h)
    narrower = JointPositionLimit(model, gain=0.5, margin=0.1).bounds(model, DT)[1]
    assert np.allclose(narrower, hi - 0.5 * 0.1 / DT)


def test_velocity_and_acceleration_limits(model):
    q = model.neutral()
    model.update(q)
    vlo, vhi = JointVelocityLimit(model, scale=0.5).bounds(model, DT)
    assert np.allclose(vhi, 0.5 * model.v_max) and np.allclose(vlo, -vhi)
    acc = JointAccelerationLimit(model)
    prev = np.linspace(-0.5, 0.5, model.nv)
    acc.set_last_integration(prev)
    lo, hi = acc.bounds(model, DT)
    assert np.allclose(hi, prev + model.a_max * DT) and np.allclose(lo, prev - model.a_max * DT)


def test_braking_bound_near_a_position_limit(model):
    q = model.neutral()
    q[3] = model.q_max[3] - 0.001  # 0.001 rad below joint 4's upper limit
    model.update(q)
    acc = JointAccelerationLimit(model)
    acc.set_last_integration(np.full(model.nv, 0.3))
    _, hi = acc.bounds(model, DT)
    assert hi[3] == pytest.approx(np.sqrt(2 * model.a_max[3] * 0.001))  # can still stop
    assert hi[0] == pytest.approx(0.3 + model.a_max[0] * DT)  # far from limits: unaffected


def test_depth_stop_row(model):
    q = Q_READY.copy()
    model.update(q)
    target = PathTarget(frame_from_z(model.R_tip[:, 2], model.p_tip - 0.004 * model.R_tip[:, 2]))
    stop = DepthStopLimit(target, planned_depth=0.010, margin=0.0005)
    assert stop.max_depth == pytest.approx(0.0095)
    assert stop.estimated_depth(model) == pytest.approx(0.004)
    G, h = stop.inequalities(model, DT)
    assert np.allclose(G[0], model.R_tip[:, 2] @ model.J_lin)
    # far from the stop: the braking bound √(2 a δ) (the one-tick bound δ/dt is looser)
    assert h[0] == pytest.approx(np.sqrt(2 * stop.a_brake * 0.0055))
    target.set(depth_estimate=0.0095 - 1e-8)  # right at the stop: reach it in one tick
    assert stop.inequalities(model, DT)[1][0] == pytest.approx(1e-8 / DT)
    target.set(depth_estimate=0.0099)  # a noisy estimate beyond the stop: bounded back-off
    assert stop.inequalities(model, DT)[1][0] == pytest.approx(-stop.max_backoff)
    with pytest.raises(InputError, match="planned_depth"):
        stop.set_planned_depth(-0.001)
    with pytest.raises(InputError, match=r"JointVelocityLimit\.scale"):
        JointVelocityLimit(model, scale=1.5)
    with pytest.raises(InputError, match=r"JointPositionLimit\.gain"):
        JointPositionLimit(model, gain=0.0)


def test_the_depth_stop_gives_way_to_bone_pushed_onto_the_drill(model):
    """The axis moving toward the tip at 0.01 m/s (−z: the bone coming onto the drill) lowers
    the row's bound by exactly 0.01 m/s; moving along the axis raises it; across, no change."""
    model.update(Q_READY)
    z = model.R_tip[:, 2]
    target = PathTarget(frame_from_z(z, model.p_tip - 0.004 * z))
    stop = DepthStopLimit(target, planned_depth=0.010, margin=0.0005)
    h0 = stop.rhs(model, DT)
    target.set(velocity=-0.01 * z)
    assert stop.rhs(model, DT) == pytest.approx(h0 - 0.01)
    target.set(velocity=0.002 * z)
    assert stop.rhs(model, DT) == pytest.approx(h0 + 0.002)
    target.set(velocity=0.01 * target.x)
    assert stop.rhs(model, DT) == pytest.approx(h0)


def test_solutions_respect_every_limit(model):
    """Random states and targets, some near the joint limits and past the depth stop: the
    commanded dq satisfies the box and depth-stop inequalities."""
    rng = np.random.default_rng(21)
    qp = make_drill_qp(model, 0.010, Q_READY, depth_margin=2e-4, velocity_scale=0.3)
    ctrl = qp.controller
    checked = 0
    for k in range(60):
        q = Q_READY + rng.uniform(-0.6, 0.6, size=model.nv)
        if k % 4 == 0:  # push a joint close to a limit
            j = rng.integers(model.nv)
            q[j] = model.q_max[j] - rng.uniform(1e-4, 0.02)
        q = np.clip(q, model.q_min + 1e-5, model.q_max - 1e-5)
        model.update(q)
        z = from_rotvec(rng.normal(scale=0.3, size=3))[:3, :3] @ model.R_tip[:, 2]
        depth = rng.uniform(0.0, 0.011)
        T = frame_from_z(z, model.p_tip - depth * z + rng.normal(scale=0.003, size=3))
        qp.target.set(T, depth_ref=0.02, depth_rate=0.005)
        dq_prev = rng.uniform(-0.2, 0.2, size=model.nv) * 0.3
        res = ctrl.solve(model, dq_prev)  # the model was updated at q above
        if not res.ok:
            continue
        checked += 1
        for lim in ctrl.limits:
            G, h = lim.inequalities(model, ctrl.dt)
            assert np.all(G @ res.dq <= h + 1e-6), lim.name
    assert checked >= 50
