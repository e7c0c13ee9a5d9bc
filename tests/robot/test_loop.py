"""The drilling loop in PyBullet with ground-truth poses: a full cycle on a moving jaw, and
stale tracking frozen / held."""

import itertools
import math

import numpy as np
import pytest

from navigation.sim.patient_motion import Breathing, CompositeMotion, Drift
from planning.errors import InputError
from planning.se3 import frame_from_z, from_rotvec, invert
from robot.controller import make_drill_qp
from robot.loop import AxisEstimate, AxisSource, DrillLoop, LinearFeed
from robot.model import RobotModel
from robot.sim.ground_truth_axis import GroundTruthAxis
from robot.sim.world import PyBulletBackend, World
from robot.supervisor import State, Supervisor, SupervisorConfig

PLANNED = 0.008


def T_jaw_path():
    z = from_rotvec((math.radians(12.0), math.radians(-5.0), 0.0))[:3, :3] @ np.array(
        [0.0, 0.0, -1.0]
    )
    return frame_from_z(z, (-0.005, 0.001, 0.0))


def make_loop(world, source, feed=5e-3):
    model = RobotModel()
    qp = make_drill_qp(model, PLANNED, world.layout.q_ready)
    sup = Supervisor(SupervisorConfig(planned_depth=PLANNED, dwell_time=0.2))
    loop = DrillLoop(PyBulletBackend(world), model, qp, sup, source, LinearFeed(feed), 0.01)
    return loop, sup


def test_full_cycle_on_a_moving_jaw():
    """approach → align → drill → dwell → retract → done; the TRUE tip path, in the jaw
    frame, stays on the planned axis and never passes the planned depth."""
    motion = CompositeMotion(
        Drift((1e-4, -5e-5, 0.0)), Breathing((0.0, 0.0, 3e-4), frequency=1 / 3)
    )
    with World(jaw_motion=motion) as world:
        world.reset_joints(world.layout.q_ready + np.array([0.02, -0.02, 0, 0.02, 0.03, -0.02, 0]))
        loop, sup = make_loop(world, GroundTruthAxis(world, T_jaw_path()))
        sup.start(0.0)
        tips = []
        for _ in range(9000):
            log = loop.tick()
            assert not (log.state is State.HOLD or log.state is State.FAULT), sup.transitions
            T = invert(world.jaw_pose("jaw") @ T_jaw_path()) @ world.link_pose("tip")
            tips.append(T[:3, 3])
            if sup.state is State.DONE:
                break
    assert [tr.to_state for tr in sup.transitions] == [
        State.APPROACH,
        State.ALIGN,
        State.DRILL,
        State.DWELL,
        State.RETRACT,
        State.DONE,
    ]
    tips = np.array(tips)
    in_bone = tips[tips[:, 2] > 0]
    assert len(in_bone) > 500
    assert np.max(np.hypot(in_bone[:, 0], in_bone[:, 1])) < 5e-5  # ≤ 0.05 mm off the axis
    assert np.max(tips[:, 2]) <= PLANNED  # never past the plan …
    assert np.max(tips[:, 2]) >= PLANNED - 2e-4 - 5e-5  # … but drilled to the stop


class FlakyTracker(AxisSource):
    """Ground truth until t_lost; then the tool marker is lost: the last pose is reported
    with its growing age, and once stale the reported axis jumps 1 cm (garbage that the loop
    must ignore: it keeps the axis frozen)."""

    def __init__(self, world, t_lost):
        self.truth = GroundTruthAxis(world, T_jaw_path())
        self.t_lost = t_lost
        self.last = None

    def estimate(self, t, q):
        if t < self.t_lost:
            self.last = self.truth.estimate(t, q)
            return self.last
        T = self.last.T_base_path.copy()
        if t - self.t_lost > 0.1:  # once stale (the stale time is 58 ms)
            T[:3, 3] += 0.01
        return AxisEstimate(T, t - self.t_lost, 0.0)


def test_stale_tracking_holds_then_retracts_on_a_frozen_axis():
    with World() as world:
        loop, sup = make_loop(world, FlakyTracker(world, t_lost=1.5))
        sup.start(0.0)
        logs = loop.run(3.0)
        assert not loop.acknowledge_retry(world.t)  # tracking still lost: refused
    states = [tr.to_state for tr in sup.transitions]
    assert State.HOLD in states and State.RETRACT in states
    hold = next(tr for tr in sup.transitions if tr.to_state is State.HOLD)
    assert hold.t == pytest.approx(1.5 + sup.config.stale_time, abs=2e-3)
    retract = next(tr for tr in sup.transitions if tr.to_state is State.RETRACT)
    assert retract.t - hold.t == pytest.approx(sup.config.retract_after, abs=2e-3)
    # the hold is a stop within the acceleration limits (no velocity step), then at rest
    i = next(k for k, lg in enumerate(logs) if lg.state is State.HOLD)
    held = [lg for lg in logs[i - 1 :] if lg.t < retract.t]
    a_dt = loop.model.a_max * loop.backend.dt
    assert all(np.all(np.abs(b.dq - a.dq) <= a_dt + 1e-12) for a, b in itertools.pairwise(held))
    assert not np.any(held[-1].dq)
    # the retraction backs out along the frozen axis: laterally still on the old axis
    after = [lg for lg in logs if lg.t > retract.t]
    assert after and max(lg.lateral for lg in after) < 1e-4


def test_linear_feed():
    feed = LinearFeed(0.002)
    feed.start(1.0, -0.001, 0.003)
    assert feed.sample(1.5) == pytest.approx((0.0, 0.002, False))
    assert feed.sample(4.0) == (0.003, 0.0, True)
    with pytest.raises(InputError, match="feed speed"):
        LinearFeed(0.0)


class BrokenTracker(AxisSource):
    """Ground truth until t_fail, then the estimator raises (a bug, a device error)."""

    def __init__(self, world, t_fail):
        self.truth = GroundTruthAxis(world, T_jaw_path())
        self.t_fail = t_fail

    def estimate(self, t, q):
        if t >= self.t_fail:
            raise RuntimeError("tracker thread died")
        return self.truth.estimate(t, q)


def test_an_exception_in_the_loop_ends_in_fault_with_the_arm_stopped():
    with World() as world:
        loop, sup = make_loop(world, BrokenTracker(world, t_fail=1.2))
        sup.start(0.0)
        logs = loop.run(1.6, until_done=False)
    failed = [lg for lg in logs if lg.t >= 1.2]
    assert failed and all(lg.state is State.FAULT for lg in failed)
    # stopped within the acceleration limits (from the last command), then at rest
    i = logs.index(failed[0])
    a_dt = loop.model.a_max * loop.backend.dt
    assert all(np.all(np.abs(b.dq - a.dq) <= a_dt + 1e-12) for a, b in zip(logs[i - 1 :], logs[i:]))
    assert not np.any(failed[-1].dq)
    assert sup.transitions[-1].to_state is State.FAULT
    assert "tracker thread died" in sup.transitions[-1].cause
    assert loop.faults and "RuntimeError" in loop.faults[0]


def test_the_arm_is_at_rest_after_a_loop_exception():
    with World() as world:
        loop, sup = make_loop(world, BrokenTracker(world, t_fail=1.0))
        sup.start(0.0)
        loop.run(1.3, until_done=False)
        assert sup.state is State.FAULT
        assert np.abs(world.joint_state().dq).max() < 1e-3


def test_the_default_feed_is_ruckig():
    from robot.feed import RuckigFeed

    with World() as world:
        loop, _ = make_loop(world, GroundTruthAxis(world, T_jaw_path()))
        loop2 = DrillLoop(
            PyBulletBackend(world), loop.model, loop.qp, loop.supervisor, loop.axis_source
        )
    assert isinstance(loop2.feed, RuckigFeed) and isinstance(loop2.retract, RuckigFeed)


class JumpingAxis(AxisSource):
    """Ground truth; once ``armed`` (a time), the reported axis jumps ``shift`` [m] sideways
    (a wrong estimate: the supervisor retracts on the lateral deviation)."""

    def __init__(self, world, shift=1e-3):
        self.truth = GroundTruthAxis(world, T_jaw_path())
        self.shift, self.armed = shift, None

    def estimate(self, t, q):
        est = self.truth.estimate(t, q)
        if self.armed is None:
            return est
        T = est.T_base_path.copy()
        T[:3, 3] += self.shift * T[:3, 0]
        return est._replace(T_base_path=T)


def true_tip(world):
    return (invert(world.jaw_pose("jaw") @ T_jaw_path()) @ world.link_pose("tip"))[:3, 3]


def test_a_retract_in_bone_leaves_straight_along_the_drill_axis():
    """The estimated axis jumps 1 mm sideways 1.5 mm deep: the supervisor retracts, and the
    TRUE tip backs out of the hole it is in (before: it was dragged ~1 mm sideways)."""
    with World() as world:
        src = JumpingAxis(world)
        loop, sup = make_loop(world, src)
        sup.start(0.0)
        lateral = []
        for _ in range(6000):
            lg = loop.tick()
            tip = true_tip(world)
            if src.armed is None and lg.state is State.DRILL and lg.depth > 1.5e-3:
                src.armed, lat0 = lg.t, float(np.hypot(*tip[:2]))
            if src.armed is not None and tip[2] > 0:
                lateral.append(float(np.hypot(*tip[:2])))
            if sup.state is State.DONE:
                break
    assert sup.abort_reason.cause.value == "lateral deviation"
    assert sup.state is State.DONE and lateral
    assert max(lateral) - lat0 < 2e-5  # < 0.02 mm sideways while in bone


class FailingSolver:
    """Wraps a controller's OSQP call: ``n`` failed solves once armed."""

    def __init__(self, ctrl):
        self.real, self.left = ctrl._osqp, 0

    def __call__(self):
        if self.left > 0:
            self.left -= 1
            return 3, 400, None  # primal infeasible
        return self.real()


def test_a_transient_solver_failure_holds_then_resumes():
    """5 failed solves while drilling: hold, the loop keeps solving, the flag clears and the
    supervisor resumes the drilling (before: it stopped solving and faulted after 0.2 s)."""
    with World() as world:
        loop, sup = make_loop(world, GroundTruthAxis(world, T_jaw_path()))
        flaky = FailingSolver(loop.qp.controller)
        loop.qp.controller._osqp = flaky
        sup.start(0.0)
        armed = False
        for _ in range(9000):
            lg = loop.tick()
            if not armed and lg.state is State.DRILL and lg.depth > 1e-3:
                flaky.left, armed = 5, True
            if sup.state in (State.DONE, State.FAULT):
                break
    to = [(tr.to_state, tr.reason.cause.value) for tr in sup.transitions]
    assert (State.HOLD, "solver fault") in to and (State.DRILL, "resume") in to
    assert sup.state is State.DONE and sup.abort_reason is None


def test_a_retry_waits_for_the_operator_and_fresh_tracking():
    with World() as world:
        loop, sup = make_loop(world, GroundTruthAxis(world, T_jaw_path()))
        assert not loop.acknowledge_retry(0.0)  # nothing to retry (idle)
        sup.start(0.0)
        loop.run(0.01)
        sup.abort(world.t, "operator")
        loop.run(3.0)
        assert sup.state is State.DONE  # retracted, and stays there …
        loop.run(0.2, until_done=False)
        assert sup.state is State.DONE
        assert loop.acknowledge_retry(world.t)  # … until acknowledged
        assert sup.state is State.APPROACH


class GapTracker(AxisSource):
    """Ground truth, except for a gap started by :meth:`lose` for ``duration`` s: a frame is
    missed at once (``overdue``), the pose ages, and the first three frames back put the axis
    1 mm sideways (a filter restarting on two frames) before it settles one frame at a time."""

    def __init__(self, world):
        self.truth = GroundTruthAxis(world, T_jaw_path())
        self.gap = self.frozen = None

    def lose(self, t, duration):
        self.gap = (t, t + duration)

    def estimate(self, t, q):
        est = self.truth.estimate(t, q)
        if self.gap is None or t < self.gap[0]:
            self.frozen = est.T_base_path
            return est
        t0, t1 = self.gap
        if t < t1:
            return AxisEstimate(self.frozen, t - t0, t - t0, overdue=True, settled_frames=0)
        n = int((t - t1) * 60)
        T = est.T_base_path.copy()
        if n < 3:
            T[:3, 3] += 1e-3 * T[:3, 0]
        return est._replace(T_base_path=T, settled_frames=max(0, n - 3))


def test_after_a_gap_in_bone_the_feed_stops_at_once_and_resumes_only_on_a_settled_axis():
    with World() as world:
        src = GapTracker(world)
        loop, sup = make_loop(world, src)
        sup.start(0.0)
        lost, lateral = None, []
        for _ in range(12000):
            loop.tick()
            T = invert(world.jaw_pose("jaw") @ T_jaw_path()) @ world.link_pose("tip")
            if lost is None and sup.state is State.DRILL and T[2, 3] > 2e-3:
                lost = world.t
                src.lose(lost, 0.2)
            if lost is not None and T[2, 3] > 0:
                lateral.append(math.hypot(T[0, 3], T[1, 3]))
            if sup.state in (State.DONE, State.FAULT):
                break
    assert lost is not None and sup.state is State.DONE and sup.abort_reason is None
    assert loop.pause_log and loop.pause_log[-1] == pytest.approx(lost, abs=2e-3)  # frame missed
    hold = next(tr for tr in sup.transitions if tr.to_state is State.HOLD)
    resume = next(tr for tr in sup.transitions if tr.reason.cause.value == "resume")
    assert hold.t == pytest.approx(lost + sup.config.stale_time, abs=2e-3)
    assert resume.t >= lost + 0.2 + (3 + loop.settle_frames) / 60 - 2e-3  # settled first
    assert max(lateral) < 1e-4  # the 1 mm jump never pulled the bur sideways in bone
    with pytest.raises(InputError, match="settle_frames"):
        DrillLoop(loop.backend, loop.model, loop.qp, sup, src, settle_frames=0)


def test_a_wider_depth_margin_stops_the_hole_that_much_shorter():
    """set_depth_margin moves the QP's stop and the supervisor's completion together: with
    1 mm the TRUE hole ends 1 mm short of the plan (ground-truth axis, still jaw)."""
    with World() as world:
        loop, sup = make_loop(world, GroundTruthAxis(world, T_jaw_path()))
        loop.set_depth_margin(1e-3)
        assert loop.qp.depth_stop.max_depth == pytest.approx(PLANNED - 1e-3)
        assert sup.config.depth_margin == 1e-3
        sup.start(0.0)
        deepest = -1.0
        for _ in range(12000):
            loop.tick()
            T = invert(world.jaw_pose("jaw") @ T_jaw_path()) @ world.link_pose("tip")
            deepest = max(deepest, T[2, 3])
            if sup.state in (State.DONE, State.FAULT):
                break
    assert sup.state is State.DONE and sup.abort_reason is None, sup.transitions
    assert deepest == pytest.approx(PLANNED - 1e-3, abs=5e-5)
    for bad in (-1e-4, math.nan, PLANNED):
        with pytest.raises(InputError, match="depth_margin"):
            loop.set_depth_margin(bad)


def drilled_to(world, depth):
    """A loop on the TRUE axis, started and ticked until it drills ``depth`` [m] deep."""
    loop, sup = make_loop(world, GroundTruthAxis(world, T_jaw_path()))
    sup.start(0.0)
    for _ in range(12000):
        log = loop.tick()
        if sup.state is State.DRILL and log.depth > depth:
            return loop, sup
    raise AssertionError(f"never drilled {depth} m deep: {sup.transitions}")


def test_a_restart_is_refused_with_the_bur_in_bone():
    """After a fault 1 mm deep, the approach would move the bur freely in bone: restart
    raises (abort first) and a retry is refused; out of bone both work."""
    from planning.errors import ProcedureOrderError

    with World() as world:
        loop, sup = drilled_to(world, 1e-3)
        sup.fault(world.t, "test: a fault in bone")
        loop.tick()
        assert loop.bur_in_bone()
        with pytest.raises(ProcedureOrderError, match=r"restart.*below the surface"):
            loop.restart(world.t)
        sup.reset(world.t)
        assert not loop.acknowledge_retry(world.t)
        # lifted out of bone (the retract's job), the same restart goes ahead
        T = loop.axis.T_base_path.copy()
        T[:3, 3] += T[:3, 2] * 3e-3  # the surface 2 mm below the tip
        loop.axis.set(T, validate=False)
        assert not loop.bur_in_bone()
        loop.restart(world.t)
        assert sup.state is State.APPROACH


def test_a_hold_in_bone_keeps_the_hard_depth_stop_on_the_plan():
    """Held 2 mm deep (relative to the patient), the QP's hard depth stop measures the tip on
    the planned axis (2 mm), not along the hold's own frame through the tip (0 mm, which
    would let the tip go a whole planned depth deeper)."""
    with World() as world:
        loop, sup = drilled_to(world, 2e-3)
        sup.hold(world.t)
        for _ in range(20):
            log = loop.tick()
        assert sup.state is State.HOLD and loop.follow_ticks > 0
        stop = loop.qp.depth_stop
        assert stop.estimated_depth(loop.model) == pytest.approx(log.depth, abs=1e-9)
        assert stop.estimated_depth(loop.model) > 1.9e-3
