"""QP controller: convergence onto the planned axis in PyBullet (ground-truth poses), the
depth stop under injected depth noise, faults → hold, one persistent OSQP."""

import math

import numpy as np
import pytest
from osqp.interface import SolverStatus

from planning.errors import InputError
from planning.se3 import angle_between, frame_from_z, from_rotvec, invert
from robot.controller import QPController, make_drill_qp
from robot.limits import Limit
from robot.model import RobotModel
from robot.sim.layout import Q_READY
from robot.sim.world import PyBulletBackend, World
from robot.tasks import LateralTask, Task


@pytest.fixture
def model():
    """A fresh model per test (its per-tick state is the test's own)."""
    return RobotModel()


def T_jaw_path(tilt_deg=10.0, entry=(0.004, 0.0, 0.0)):
    z = from_rotvec((math.radians(tilt_deg), 0.0, 0.0))[:3, :3] @ np.array([0.0, 0.0, -1.0])
    return frame_from_z(z, entry)


def tick(ctrl, model, q, dq_prev=None):
    """One tick as the loop runs it: the model's owner updates it, the controller solves."""
    model.update(q)
    return ctrl.solve(model, dq_prev)


def test_converges_onto_the_axis_in_pybullet(model):
    """From ~3 cm and ~10° away, 1000 ticks (1 s) of the QP on PyBullet's joint servos put
    the TRUE tip on the axis at the pre-entry depth with the drill aligned."""
    with World(mode="servo") as world:
        backend = PyBulletBackend(world)
        world.reset_joints(Q_READY + np.array([0.03, -0.025, 0.0, 0.02, 0.04, -0.03, 0.0]))
        qp = make_drill_qp(model, 0.010, Q_READY)
        T_path = world.T_base_jaw @ T_jaw_path()
        qp.target.set(T_path, depth_ref=-0.005)
        tip0 = invert(T_path) @ world.link_pose("tip")
        assert np.linalg.norm(tip0[:3, 3]) > 0.02
        assert math.degrees(angle_between(tip0[:3, 2], (0, 0, 1))) > 5.0
        dq = np.zeros(model.nv)
        for _ in range(1000):
            js = backend.read_joints()
            res = tick(qp.controller, model, js.q, dq)
            assert res.ok, res.fault
            dq = res.dq
            backend.command_velocity(dq)
            backend.step()
        tip = invert(T_path) @ world.link_pose("tip")  # ground truth from PyBullet
    assert np.hypot(*tip[:2, 3]) < 2e-5  # lateral < 0.02 mm
    assert abs(tip[2, 3] + 0.005) < 2e-5  # at the reference depth
    assert math.degrees(angle_between(tip[:3, 2], (0, 0, 1))) < 0.01  # tip z in path frame


@pytest.mark.parametrize("with_stop", [True, False])
def test_depth_stop_holds_under_depth_noise(model, with_stop):
    """The feed asks for 1 mm beyond the plan; the depth estimate carries white noise
    (σ = 0.05 mm per tick).  With the hard stop (margin 0.25 mm = 5σ) the TRUE depth reaches
    the stop but never the plan; without it the tip goes past the plan (the test can fail)."""
    planned, sigma = 0.008, 5e-5
    rng = np.random.default_rng(4)
    q = Q_READY.copy()
    model.update(q)
    z = model.R_tip[:, 2]
    T = frame_from_z(z, model.p_tip + 0.0005 * z)  # tip 0.5 mm above the entry, aligned
    qp = make_drill_qp(model, planned, Q_READY, T_base_path=T, depth_margin=5 * sigma)
    if not with_stop:
        qp.depth_stop.margin = -1.0  # disable: the bound is 1 m below the plan
    dq, d_ref, true_depths = np.zeros(model.nv), -0.0005, []
    for _ in range(6000):
        d_ref = min(planned + 0.001, d_ref + 0.003 * qp.controller.dt)  # 3 mm/s feed
        true_depth = qp.target.depth_of(model.p_tip)
        qp.target.set(
            depth_ref=d_ref, depth_rate=0.003, depth_estimate=true_depth + rng.normal(0, sigma)
        )
        res = tick(qp.controller, model, q, dq)
        assert res.ok, res.fault
        dq = res.dq
        q = model.integrate(q, dq, qp.controller.dt)
        model.update(q)
        true_depths.append(qp.target.depth_of(model.p_tip))
    deepest = max(true_depths)
    if with_stop:
        assert deepest <= planned  # never past the plan (violation criterion: plan + 0.1 mm)
        assert deepest >= planned - 5 * sigma - 1e-4  # and it did drill to the stop
    else:
        assert deepest > planned + 5e-4


def test_a_start_outside_a_limit_recovers_inward_at_the_acceleration_limit(model):
    """1e-4 rad past joint 4's upper limit, at rest: the position bound asks for −0.05 rad/s
    at once, the acceleration box allows ±a_max·dt.  The box is made feasible (not a fault):
    joint 4 moves inward at exactly −a·dt, then −2a·dt; from then on the position bound
    γ·(q_max − q)/dt is reachable and the joint follows it back inside."""
    qp = make_drill_qp(model, 0.010, Q_READY, T_base_path=np.eye(4))
    ctrl, a, dt = qp.controller, model.a_max[3], qp.controller.dt
    q = Q_READY.copy()
    q[3] = model.q_max[3] + 1e-4
    dq = np.zeros(model.nv)
    for k in (1, 2):
        res = tick(ctrl, model, q, dq)
        assert res.ok and res.status == "solved", res.fault
        assert res.dq[3] == pytest.approx(-k * a * dt, rel=1e-9)
        dq, q = res.dq, q + res.dq * dt
    res = tick(ctrl, model, q, dq)
    assert -3 * a * dt - 1e-12 <= res.dq[3] <= 0.5 * (model.q_max[3] - q[3]) / dt + 1e-12
    dq, q = res.dq, q + res.dq * dt
    for _ in range(200):
        res = tick(ctrl, model, q, dq)
        assert res.ok
        dq, q = res.dq, q + res.dq * dt
    assert q[3] < model.q_max[3] and ctrl.bound_conflicts >= 2 and ctrl.faults == 0


def test_feasible_box_known_answers(model):
    """Pinned to the hard box's point nearest the soft bounds; an overspeed names its joint."""
    from robot.limits import JointAccelerationLimit, JointVelocityLimit, feasible_box

    acc, vel = JointAccelerationLimit(model), JointVelocityLimit(model)
    dt, a, v = 1e-3, model.a_max, model.v_max
    acc.set_last_integration(np.zeros(model.nv))
    lo, hi = np.full(model.nv, -1.0), np.full(model.nv, 1.0)
    # the intersected bounds: a soft bound ≥ 0.05 rad/s from rest meets the hard a·dt
    lo[0], hi[0] = 0.05, a[0] * dt
    lo[1], hi[1] = -a[1] * dt, -0.05  # the same downward
    lo[2], hi[2] = 2e-3, 1e-3  # soft bounds conflicting inside the hard box: their middle
    assert feasible_box(model, [acc, vel], dt, lo, hi) is None
    assert lo[0] == hi[0] == pytest.approx(a[0] * dt)
    assert lo[1] == hi[1] == pytest.approx(-a[1] * dt)
    assert lo[2] == hi[2] == pytest.approx(1.5e-3)
    assert lo[3] == -1.0 and hi[3] == 1.0  # feasible joints untouched
    over = np.zeros(model.nv)
    over[4] = v[4] + 10 * a[4] * dt  # beyond v_max + a·dt: the hard box itself is empty
    acc.set_last_integration(over)
    lo, hi = np.full(model.nv, -1.0), np.full(model.nv, 1.0)
    lo[4], hi[4] = 2.0, 1.0
    assert feasible_box(model, [acc, vel], dt, lo, hi) == 4


def test_an_overspeed_holds_and_names_the_joint(model):
    qp = make_drill_qp(model, 0.010, Q_READY, T_base_path=np.eye(4))
    q = Q_READY.copy()
    q[3] = model.q_max[3] + 0.01  # joint 4 past its upper limit …
    dq = np.zeros(model.nv)
    dq[3] = model.v_max[3] + 1.0  # … and moving out faster than the velocity limit
    res = tick(qp.controller, model, q, dq)  # must not raise
    assert not res.ok and res.status == "infeasible bounds"
    assert "joint4" in res.fault and "overspeed" in res.fault
    assert np.all(res.dq == 0.0)
    assert qp.controller.faults == 1


@pytest.mark.parametrize(
    ("code", "ok"), [(SolverStatus.OSQP_SOLVED, True), (SolverStatus.OSQP_SOLVED_INACCURATE, False)]
)
def test_only_solved_is_accepted(model, code, ok):
    """``solved inaccurate`` is a solver failure (hold), not a success."""
    qp = make_drill_qp(model, 0.010, Q_READY, T_base_path=np.eye(4))
    ctrl = qp.controller
    real = ctrl._osqp

    def status_as(code=int(code)):
        _, iters, x = real()
        return code, iters, x

    ctrl._osqp = status_as
    res = tick(ctrl, model, Q_READY, np.zeros(model.nv))
    assert res.ok is ok
    if not ok:
        assert res.status == "solver" and "solved inaccurate" in res.fault
        assert np.all(res.dq == 0.0)


class Contradiction(Limit):
    """dq_0 ≤ −1 and dq_0 ≥ 1: a primal-infeasible QP."""

    name = "contradiction"
    rows = 2

    def inequalities(self, model, dt):
        G = np.zeros((2, model.nv))
        G[0, 0], G[1, 0] = 1.0, -1.0
        return G, np.array([-1.0, -1.0])


class Broken(Task):
    name = "broken"

    def __init__(self):
        super().__init__(1, 1.0, 1.0)
        self.fail = False

    def error(self, model):
        if self.fail:
            raise RuntimeError("sensor glitch")
        return np.zeros(1)

    def jacobian(self, model):
        return np.zeros((1, model.nv))


def test_solver_failure_and_exceptions_hold(model):
    model.update(Q_READY)
    T = frame_from_z(model.R_tip[:, 2], model.p_tip + np.array([0.003, 0.002, 0.001]))
    qp = make_drill_qp(model, 0.010, Q_READY, T_base_path=T)
    ctrl = QPController(model, qp.controller.tasks, [Contradiction()])
    res = tick(ctrl, model, Q_READY, np.zeros(model.nv))
    assert not res.ok and res.status == "solver" and "infeasible" in res.fault
    assert np.all(res.dq == 0.0)
    broken = Broken()
    ctrl2 = QPController(model, [*qp.controller.tasks, broken], [])
    assert tick(ctrl2, model, Q_READY).ok
    broken.fail = True
    res = tick(ctrl2, model, Q_READY)
    assert not res.ok and res.status == "exception" and "sensor glitch" in res.fault
    res = tick(ctrl2, model, np.full(model.nv, np.nan))  # a bad q from the backend
    assert not res.ok and np.all(res.dq == 0.0)


def test_one_persistent_solver_fast_path_equals_public_api(model):
    rng = np.random.default_rng(2)
    fast = make_drill_qp(model, 0.010, Q_READY, T_base_path=np.eye(4))
    slow = make_drill_qp(model, 0.010, Q_READY, T_base_path=np.eye(4), fast_path=False)
    assert fast.controller.fast_path and not slow.controller.fast_path
    solver_ext = fast.controller.solver._solver
    sparsity = fast.controller.qp.sparsity
    n_px, n_ax = sparsity.Px.size, sparsity.Ax.size
    q = Q_READY.copy()
    model.update(q)
    T = frame_from_z(model.R_tip[:, 2], model.p_tip + np.array([0.002, 0.001, -0.003]))
    for k in range(30):
        qk = q + rng.normal(scale=0.01, size=model.nv)
        for qp in (fast, slow):
            qp.target.set(T, depth_ref=-0.002 + 1e-4 * k)
        a = tick(fast.controller, model, qk)
        b = tick(slow.controller, model, qk)
        assert a.ok and b.ok
        assert np.allclose(a.dq, b.dq, atol=1e-6)
    assert fast.controller.solver._solver is solver_ext  # never set up again
    assert fast.controller.qp.sparsity is sparsity  # built once
    assert sparsity.Px.size == n_px and sparsity.Ax.size == n_ax
    # P is the upper triangle in CSC order: Px = H[i, j] for i <= j, column by column
    H = fast.controller.qp.objective.H
    expected = [H[i, j] for j in range(model.nv) for i in range(j + 1)]
    assert np.allclose(sparsity.Px, expected)


def test_bad_construction(model):
    with pytest.raises(InputError, match="tasks"):
        QPController(model, [])
    with pytest.raises(InputError, match="dt"):
        QPController(model, [LateralTask(make_drill_qp(model, 0.01).target)], dt=0.0)


@pytest.mark.parametrize("feedforward", [True, False])
def test_patient_motion_feedforward_removes_the_lag(model, feedforward):
    """The axis drifts at 0.5 mm/s and turns at 0.5°/s: with the motion given as feed-forward
    the tip stays on it (< 1 µm, < 0.001°); without, it lags by ≈ v/gain = 25 µm."""
    q = Q_READY.copy()
    model.update(q)
    T0 = frame_from_z(model.R_tip[:, 2], model.p_tip + 0.002 * model.R_tip[:, 2])
    qp = make_drill_qp(model, 0.010, Q_READY, T_base_path=T0)
    v, w = np.array([5e-4, 0.0, 0.0]), np.array([0.0, math.radians(0.5), 0.0])
    dq = np.zeros(model.nv)
    for k in range(1500):
        t = k * qp.controller.dt
        T = from_rotvec(w * t, v * t) @ T0  # about the base origin: v_point = v + ω × p
        T[:3, 3] = T0[:3, 3] + v * t  # … keep the entry drifting at exactly v
        kw = {"velocity": v, "angular_velocity": w} if feedforward else {}
        qp.target.set(T, depth_ref=0.0, **kw)
        res = tick(qp.controller, model, q, dq)
        assert res.ok
        dq = res.dq
        q = model.integrate(q, dq, qp.controller.dt)
        model.update(q)
    lateral, angle, _ = qp.target.deviations(model.p_tip, model.R_tip[:, 2])
    if feedforward:
        assert lateral < 1e-6 and math.degrees(angle) < 1e-3
    else:
        assert 1.5e-5 < lateral < 4e-5  # ≈ 0.5 mm/s ÷ 20/s


def test_the_controller_is_built_once_into_typed_pieces(model):
    """``build_qp`` gives the objective ``(H, c)``, the rows ``(G, h)`` and the fixed pattern;
    the acceleration limit is told the last period's velocity explicitly before each solve."""
    model.update(Q_READY)
    qp = make_drill_qp(model, 0.010, Q_READY, T_base_path=np.eye(4))
    ctrl = qp.controller
    H, c = ctrl.qp.objective
    G, h = ctrl.qp.rows.constraint
    assert H.shape == (model.nv, model.nv) and c.shape == (model.nv,)
    assert G.shape == (1, model.nv) and h.shape == (1,)  # the depth stop
    accel = next(lim for lim in ctrl.limits if lim.name == "joint_acceleration")
    assert ctrl.qp.last_integration == [accel, qp.depth_stop]
    prev = np.full(model.nv, 0.01)
    res = ctrl.solve(model, prev)
    assert res.ok
    np.testing.assert_array_equal(accel.dq_prev, prev)
    np.testing.assert_array_equal(qp.depth_stop.dq_prev, prev)
    np.testing.assert_array_equal(ctrl.dq_prev, res.dq)  # the next tick's default
