"""Safety supervisor: nominal sequence, stale tracking → hold within one tick → retract,
deviations and depth stop → retract, solver/joint faults → hold → fault."""

import logging
import math

import pytest

from planning.errors import InputError, ProcedureOrderError
from robot.supervisor import (
    Cause,
    Observation,
    Reason,
    State,
    Supervisor,
    SupervisorConfig,
    SupervisorLimits,
)

DT = 1e-3
CFG = SupervisorConfig(planned_depth=0.010, depth_margin=2e-4, standoff=5e-3)


def obs(t, lateral=1e-5, angle=1e-4, depth=-5e-3, age=0.02, **kw):
    return Observation(t, age, age, lateral, angle, depth, **kw)


def run_to(sup, state, t0=0.0, **kw):
    """Feed nominal observations until ``state``; returns the time reached."""
    t = t0
    for _ in range(100000):
        if sup.state is state:
            return t
        depth = kw.get("depth", -5e-3)
        if sup.state is State.DRILL:
            depth = min(CFG.planned_depth - CFG.depth_margin, -5e-3 + (t - t0) * 0.002)
        elif sup.state in (State.DWELL,):
            depth = CFG.planned_depth - CFG.depth_margin
        sup.step(obs(t, depth=depth))
        t += DT
    raise AssertionError(f"never reached {state}")


def test_nominal_sequence_is_logged(caplog):
    sup = Supervisor(CFG)
    assert sup.command().hold  # idle holds
    with caplog.at_level(logging.INFO, logger="robot.supervisor"):
        sup.start(0.0)
        run_to(sup, State.DRILL)
        assert sup.command().feed and not sup.command().hold
        t = run_to(sup, State.RETRACT)
        sup.step(obs(t, depth=-5e-3 + 1e-4))
    assert sup.state is State.DONE
    path = [tr.to_state for tr in sup.transitions]
    assert path == [
        State.APPROACH,
        State.ALIGN,
        State.DRILL,
        State.DWELL,
        State.RETRACT,
        State.DONE,
    ]
    assert [tr.cause for tr in sup.transitions][3] == "planned depth reached"
    assert "align -> drill (aligned)" in caplog.text
    # align needs settle_time of continuous alignment
    align, drill = sup.transitions[1], sup.transitions[2]
    assert drill.t - align.t >= CFG.settle_time - 1e-9
    with pytest.raises(ProcedureOrderError, match=r"supervisor\.start"):
        sup.start(1.0)
    sup.reset(10.0)
    assert sup.state is State.IDLE


def test_stale_tracking_holds_within_one_tick_then_resumes():
    sup = Supervisor(CFG)
    sup.start(0.0)
    t = run_to(sup, State.DRILL)
    stale = CFG.stale_time
    cmd = sup.step(obs(t, depth=0.002, age=stale - 1e-3))
    assert cmd.state is State.DRILL and cmd.feed
    cmd = sup.step(Observation(t + DT, stale + 1e-3, 0.02, 1e-5, 1e-4, 0.002))  # too old
    assert cmd.state is State.HOLD and cmd.hold and not cmd.feed  # the very same tick
    assert "stale tracking" in sup.transitions[-1].cause
    # fresh again: resume after resume_time
    t2 = t + 2 * DT
    while sup.state is State.HOLD:
        sup.step(obs(t2, depth=0.002))
        t2 += DT
        assert t2 - t < 0.1
    assert sup.state is State.DRILL
    assert sup.transitions[-1].cause.startswith("resume after stale tracking")


def test_lasting_tracking_loss_retracts_and_nan_age_is_stale():
    sup = Supervisor(CFG)
    sup.start(0.0)
    t = run_to(sup, State.DRILL)
    t_lost = t
    while sup.state is not State.RETRACT:
        cmd = sup.step(Observation(t, 0.01, math.nan, 1e-5, 1e-4, 0.003))  # patient: NaN age
        assert cmd.state in (State.HOLD, State.RETRACT)
        t += DT
    assert t - t_lost == pytest.approx(CFG.retract_after, abs=2 * DT)
    assert sup.command().retract and not sup.command().hold
    assert "tracking lost" in sup.abort_cause
    # retraction goes on without tracking, and ends at the standoff
    sup.step(Observation(t, math.inf, math.inf, 1e-5, 1e-4, 0.0))
    assert sup.state is State.RETRACT
    sup.step(Observation(t + DT, math.inf, math.inf, 1e-5, 1e-4, -CFG.standoff))
    assert sup.state is State.DONE


@pytest.mark.parametrize(
    "bad, kind, text",
    [
        ({"lateral": 6e-4}, Cause.LATERAL_DEVIATION, "lateral deviation 0.600 mm"),
        ({"angle": math.radians(2.5)}, Cause.ANGLE_DEVIATION, "angle deviation 2.50 deg"),
        ({"depth": 0.0102}, Cause.DEPTH_BEYOND_PLAN, "depth stop: depth 10.200 mm beyond plan"),
    ],
)
def test_deviation_during_drilling_retracts(bad, kind, text):
    sup = Supervisor(CFG)
    sup.start(0.0)
    t = run_to(sup, State.DRILL)
    kw = {"depth": 0.003, **bad}
    cmd = sup.step(obs(t, **kw))
    assert cmd.state is State.RETRACT and cmd.retract
    reason = sup.transitions[-1].reason
    assert reason.cause is kind and sup.abort_reason == reason
    assert reason.value == pytest.approx(next(iter(bad.values())))
    assert sup.transitions[-1].cause == text == str(reason)
    assert reason.cause.retryable is (kind is not Cause.DEPTH_BEYOND_PLAN)


def test_reasons_compose_their_messages_from_fields():
    stale = Reason(Cause.STALE_TRACKING, ages=(0.0514, 0.02))
    assert stale.message == "stale tracking (tool 51 ms, patient 20 ms)"
    assert Reason(Cause.RESUME, after=stale).message == f"resume after {stale.message}"
    assert Reason(Cause.SOLVER_FAULT, 0.2).message == "solver fault for 0.200 s"
    assert Reason(Cause.JOINT_LIMIT, during=State.RETRACT).message == "joint limit during retract"
    assert Reason(Cause.TRACKING_LOST, 0.5).cause.retryable
    assert Reason(Cause.EXTERNAL, text="loop exception: boom").message == "loop exception: boom"
    assert not Cause.EXTERNAL.retryable and not Cause.OPERATOR_ABORT.retryable


def test_supervisor_limits_are_typed_and_fill_the_config():
    lim = SupervisorLimits(dwell_time=0.05)
    cfg = SupervisorConfig.for_plan(0.01, 1e-4, 3e-3, lim)
    assert (cfg.planned_depth, cfg.depth_margin, cfg.standoff) == (0.01, 1e-4, 3e-3)
    assert cfg.dwell_time == 0.05 and cfg.limits == lim
    assert SupervisorConfig.for_plan(0.01, 1e-4, 3e-3) == SupervisorConfig(0.01, 1e-4, 3e-3)
    with pytest.raises(InputError, match=r"SupervisorLimits\.retract_tol"):
        SupervisorLimits(retract_tol=math.nan)
    with pytest.raises(InputError, match=r"SupervisorLimits\.stale_time"):
        SupervisorLimits(stale_time=0.0)


def test_solver_and_joint_faults_hold_then_fault():
    sup = Supervisor(CFG)
    sup.start(0.0)
    t = run_to(sup, State.ALIGN)
    cmd = sup.step(obs(t, solver_ok=False))
    assert cmd.state is State.HOLD and cmd.hold
    assert sup.transitions[-1].cause == "solver fault"
    t0 = t
    while sup.state is State.HOLD:
        t += DT
        sup.step(obs(t, joints_ok=False))
    assert sup.state is State.FAULT and "joint limit" in sup.transitions[-1].cause
    assert t - t0 == pytest.approx(CFG.fault_after, abs=2 * DT)
    assert sup.step(obs(t + DT)).hold  # fault is terminal
    assert sup.state is State.FAULT
    sup.reset(t + 2 * DT)
    assert sup.state is State.IDLE


def test_operator_abort_and_bad_config():
    sup = Supervisor(CFG)
    sup.start(0.0)
    sup.abort(0.01)
    assert sup.state is State.RETRACT and sup.abort_cause == "operator abort"
    with pytest.raises(InputError, match=r"SupervisorConfig\.stale_time"):
        SupervisorConfig(planned_depth=0.01, stale_time=-1.0)
    with pytest.raises(InputError, match="planned_depth"):
        SupervisorConfig(planned_depth=1e-4, depth_margin=2e-4)


def test_a_force_fault_in_bone_retracts_at_once_whatever_else_holds():
    """Drilling: the flange's force verdict retracts the tick it is seen (retryable), also
    from a hold that interrupted the drilling (bone jerked onto the bur while tracking is
    stale)."""
    sup = Supervisor(CFG)
    sup.start(0.0)
    t = run_to(sup, State.DRILL)
    cmd = sup.step(obs(t, depth=1e-3, force_ok=False, force_text="axial force 31 N > 30 N"))
    assert cmd.retract and sup.state is State.RETRACT
    assert sup.abort_reason.cause is Cause.FORCE and sup.abort_reason.cause.retryable
    assert sup.abort_cause == "force limit: axial force 31 N > 30 N"
    sup = Supervisor(CFG)
    sup.start(0.0)
    t = run_to(sup, State.DRILL)
    sup.step(obs(t, depth=1e-3, age=1.0))  # stale: hold
    assert sup.state is State.HOLD
    sup.step(obs(t + DT, depth=1e-3, age=1.0, monitor_ok=False, force_ok=False))
    assert sup.state is State.RETRACT and sup.abort_reason.cause is Cause.FORCE


def test_a_force_fault_in_air_holds_and_resumes_once_clear():
    sup = Supervisor(CFG)
    sup.start(0.0)
    t = run_to(sup, State.ALIGN)
    sup.step(obs(t, force_ok=False, force_text="lateral force (collision) 14 N > 12 N"))
    assert sup.state is State.HOLD and sup.hold_reason.cause is Cause.FORCE
    for k in range(1, 300):  # never resumes, retracts nor faults while it lasts
        sup.step(obs(t + k * DT, force_ok=False))
    assert sup.state is State.HOLD
    t += 300 * DT
    for k in range(30):
        sup.step(obs(t + k * DT))
    assert sup.state is State.ALIGN  # resumed after resume_time


def test_operator_hold_is_latched_until_released():
    """``hold`` stops a drilling at once; neither the resume timer, nor stale tracking, nor a
    solver fault ends it (no retract, no fault) until ``release``; then it resumes as any hold."""
    sup = Supervisor(CFG)
    sup.start(0.0)
    t = run_to(sup, State.DRILL)
    sup.hold(t)
    assert sup.state is State.HOLD and sup.operator_hold
    assert sup.hold_reason.cause is Cause.OPERATOR_HOLD and sup.hold_cause == "operator hold"
    assert sup.command().hold and not sup.command().feed
    for k in range(1, 3000):  # 3 s: longer than retract_after and fault_after
        o = obs(t + k * DT, depth=1e-3, age=1.0 if k % 2 else 0.02, solver_ok=k % 3 != 0)
        sup.step(o)
    assert sup.state is State.HOLD and sup.operator_hold
    t += 3000 * DT
    sup.release(t)
    for k in range(100):
        sup.step(obs(t + k * DT, depth=1e-3))
    assert sup.state is State.DRILL and not sup.operator_hold
    assert sup.transitions[-1].cause.startswith("resume after operator hold")


def test_operator_hold_keeps_the_force_retract_and_is_refused_when_idle():
    sup = Supervisor(CFG)
    with pytest.raises(ProcedureOrderError, match=r"supervisor\.hold: got idle"):
        sup.hold(0.0)
    sup.start(0.0)
    t = run_to(sup, State.DRILL)
    sup.hold(t)
    sup.step(obs(t + DT, depth=1e-3, force_ok=False, force_text="axial force 31 N > 30 N"))
    assert sup.state is State.RETRACT and not sup.operator_hold  # bone on the bur: out


def _held_in_bone(depth=1.5e-3):
    """A supervisor drilling at ``depth`` that lost tracking: held, resume state drill."""
    sup = Supervisor(CFG)
    sup.start(0.0)
    t = run_to(sup, State.DRILL)
    sup.step(obs(t, depth=depth, age=CFG.stale_time + 1e-3))
    assert sup.state is State.HOLD and sup.resume_state is State.DRILL
    return sup, t + DT


def test_a_resume_in_bone_waits_for_a_settled_axis_and_retracts_when_it_disagrees():
    """Tracking back after a hold with the bur in bone: nothing moves while the axis is not
    settled; a tracked axis 0.4 mm off the drill's (a jumped estimate) retracts along the
    drill's axis instead of steering toward it (scenarios 76, 88, 208 of seed 0 steered the
    bur 0.8–2.7 mm sideways); 0.1 mm off resumes."""
    sup, t = _held_in_bone()
    for _ in range(200):  # fresh ages but not settled: still held, no resume
        sup.step(obs(t, depth=1.5e-3, lateral=1e-4, settled=False))
        t += DT
    assert sup.state is State.HOLD
    sup.step(obs(t, depth=1.5e-3, lateral=4e-4))
    sup.step(obs(t + CFG.resume_time, depth=1.5e-3, lateral=4e-4))
    assert sup.state is State.RETRACT and sup.abort_reason.cause is Cause.AXIS_MISMATCH
    assert sup.abort_reason.cause.retryable
    assert "lateral 0.400 mm" in sup.abort_cause

    sup, t = _held_in_bone()
    sup.step(obs(t, depth=1.5e-3, angle=math.radians(1.5)))
    sup.step(obs(t + CFG.resume_time, depth=1.5e-3, angle=math.radians(1.5)))
    assert sup.state is State.RETRACT and "angle 1.50 deg" in sup.abort_cause

    sup, t = _held_in_bone()
    sup.step(obs(t, depth=1.5e-3, lateral=1e-4))
    sup.step(obs(t + CFG.resume_time, depth=1.5e-3, lateral=1e-4))
    assert sup.state is State.DRILL and sup.transitions[-1].reason.cause is Cause.RESUME


def test_a_hold_above_the_bone_resumes_without_the_axis_check_and_unsettled_retracts_late():
    sup, t = _held_in_bone(depth=-1e-3)  # the bur above the entry: the QP may steer
    sup.step(obs(t, depth=-1e-3, lateral=4e-4))
    sup.step(obs(t + CFG.resume_time, depth=-1e-3, lateral=4e-4))
    assert sup.state is State.DRILL
    sup, t = _held_in_bone()
    t_hold = sup.transitions[-1].t
    while sup.state is State.HOLD:  # an axis that never settles counts as lost tracking
        sup.step(obs(t, depth=1.5e-3, settled=False))
        t += DT
    assert sup.state is State.RETRACT and sup.abort_reason.cause is Cause.TRACKING_LOST
    assert t - t_hold == pytest.approx(CFG.retract_after, abs=2 * DT)


def test_an_unsettled_axis_holds_a_working_state():
    sup = Supervisor(CFG)
    sup.start(0.0)
    t = run_to(sup, State.DRILL)
    sup.step(obs(t, depth=1e-3, settled=False))
    assert sup.state is State.HOLD and sup.hold_reason.cause is Cause.UNSETTLED
    with pytest.raises(InputError, match="resume_lateral"):
        SupervisorLimits(resume_lateral=-1.0)


def test_the_singularity_guard_holding_is_a_typed_hold_that_faults_if_it_lasts():
    sup = Supervisor(CFG)
    sup.start(0.0)
    t = run_to(sup, State.DRILL)
    sup.step(obs(t, depth=1e-3, dexterity_ok=False))
    assert sup.state is State.HOLD and sup.hold_reason.cause is Cause.SINGULARITY
    while sup.state is State.HOLD:
        t += DT
        sup.step(obs(t, depth=1e-3, dexterity_ok=False))
    assert sup.state is State.FAULT and sup.transitions[-1].cause.startswith("singularity for")
    sup = Supervisor(CFG)
    sup.start(0.0)
    t = run_to(sup, State.DRILL)
    sup.step(obs(t, depth=-1e-3, dexterity_ok=False))
    sup.step(obs(t + DT, depth=-1e-3))
    sup.step(obs(t + DT + CFG.resume_time, depth=-1e-3))
    assert sup.state is State.DRILL  # the guard released: resumes


def _monitor_held(depth, state=State.DRILL):
    """A supervisor in ``state`` at ``depth`` whose camera monitor failed: held."""
    sup = Supervisor(CFG)
    sup.start(0.0)
    t = run_to(sup, state)
    sup.step(obs(t, depth=depth, monitor_ok=False, monitor_text="camera_pose: latched"))
    assert sup.state is State.HOLD and sup.hold_reason.cause is Cause.MONITOR
    return sup, t


def _hold_while_failing(sup, t, depth, seconds):
    t_end = t + seconds
    while sup.state is State.HOLD and t < t_end:
        t += DT * 10
        sup.step(obs(t, depth=depth, monitor_ok=False, monitor_text="camera_pose: latched"))
    return t


def test_a_latched_monitor_retracts_a_bur_in_bone_at_monitor_retract_after():
    """A camera bump with the bur 1.5 mm in bone: held while the operator may re-register,
    then out along the drill's axis (not retryable: the camera must be re-registered),
    even under the operator's hold."""
    lim = CFG.monitor_retract_after
    assert lim == SupervisorLimits().monitor_retract_after == 5.0
    sup, t0 = _monitor_held(1.5e-3)
    t = _hold_while_failing(sup, t0, 1.5e-3, 10.0)
    assert sup.state is State.RETRACT and sup.command().retract
    assert t - t0 == pytest.approx(lim, abs=10 * DT + 1e-9)
    reason = sup.abort_reason
    assert reason.cause is Cause.MONITOR and not reason.cause.retryable
    assert sup.abort_cause == f"monitor fault for {reason.value:.3f} s: camera_pose: latched"
    # the operator's hold (re-registering) does not stop the clock
    sup, t0 = _monitor_held(1.5e-3, State.DWELL)
    sup.hold(t0 + 0.2)
    t = _hold_while_failing(sup, t0, 1.5e-3, 10.0)
    assert sup.state is State.RETRACT and t - t0 == pytest.approx(lim, abs=10 * DT + 1e-9)
    # within the margin above the surface counts as in bone too
    sup, t0 = _monitor_held(-0.3e-3)
    _hold_while_failing(sup, t0, -0.3e-3, 10.0)
    assert sup.state is State.RETRACT


def test_a_latched_monitor_out_of_bone_keeps_holding_and_a_clear_resets_the_clock():
    sup, t0 = _monitor_held(-2e-3)  # drilling, still 2 mm above the surface
    _hold_while_failing(sup, t0, -2e-3, 8.0)
    assert sup.state is State.HOLD
    sup, t0 = _monitor_held(-5e-3, State.ALIGN)  # at the pre-entry pose
    _hold_while_failing(sup, t0, -5e-3, 8.0)
    assert sup.state is State.HOLD
    # re-registered within the time: resumes; a cleared monitor restarts the clock
    sup, t0 = _monitor_held(1.5e-3)
    t = _hold_while_failing(sup, t0, 1.5e-3, 4.0)
    sup.step(obs(t + DT, depth=1.5e-3, age=1.0))  # cleared, tracking not yet back: held
    assert sup.state is State.HOLD
    t = _hold_while_failing(sup, t + 2 * DT, 1.5e-3, 4.0)
    assert sup.state is State.HOLD  # 4 s since the new failure: still within the limit
    with pytest.raises(InputError, match=r"SupervisorLimits\.monitor_retract_after"):
        SupervisorLimits(monitor_retract_after=math.nan)


def test_resume_counts_the_surface_margin_as_in_bone():
    """The served depth is wrong by up to ``surface_margin`` (0.5 mm): a resume at −0.3 mm
    estimated is checked for an axis mismatch, at −0.7 mm it is not; a NaN depth is."""
    assert CFG.surface_margin == SupervisorLimits().surface_margin == 5e-4
    for depth, to in ((-0.3e-3, State.RETRACT), (-0.7e-3, State.DRILL), (math.nan, State.RETRACT)):
        sup, t = _held_in_bone(depth=depth)
        sup.step(obs(t, depth=depth, lateral=4e-4))
        sup.step(obs(t + CFG.resume_time, depth=depth, lateral=4e-4))
        assert sup.state is to, depth
        if to is State.RETRACT:
            assert sup.abort_reason.cause is Cause.AXIS_MISMATCH
    with pytest.raises(InputError, match=r"SupervisorLimits\.surface_margin"):
        SupervisorLimits(surface_margin=-1e-4)
