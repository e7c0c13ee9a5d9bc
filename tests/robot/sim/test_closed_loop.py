"""The closed loop in PyBullet with the image-level tracker in the loop: one planned implant
drilled on a drifting, breathing jaw; stale tracking holds within one tick; the depth stop
holds under injected depth noise.  Short, seeded trials (fast feed, shallow hole)."""

import itertools
import math

import numpy as np
import pytest

from navigation.sim.freehand import Occlusion
from navigation.sim.jaw_motion import Jerk
from navigation.sim.patient_motion import PatientMotion
from planning.errors import ReachabilityError
from planning.outcome import DEPTH_STOP_TOLERANCE
from planning.plan import Implant
from planning.trajectory import FeedLimits
from robot.sim.closed_loop import ClosedLoopTrial, TrialConfig, trial_phantom
from robot.supervisor import State, SupervisorLimits
from robot.tracked_axis import TrackingConfig

FAST = FeedLimits(
    feed_rate=6e-3,
    feed_acceleration=60e-3,
    feed_jerk=600e-3,
    retract_rate=20e-3,
    retract_acceleration=200e-3,
    retract_jerk=2000e-3,
)
DEPTH = 4e-3
DRIFT = PatientMotion(
    drift_velocity=(4e-5, -3e-5, 1e-5),
    rotation_drift=(0.0, 0.0, math.radians(0.01)),
    breathing_amplitude=(0.0, 5e-5, 1e-4),
    breathing_frequency=0.3,
    center=(-0.07, 0.0, 0.03),
)


def shallow_implant() -> Implant:
    imp = trial_phantom(4).plan.implant()
    return Implant.from_axis(imp.site, imp.entry, imp.axis, imp.length, imp.diameter, DEPTH)


def config(**kw) -> TrialConfig:
    base = dict(
        seed=5,
        implant=shallow_implant(),
        motion=DRIFT,
        feed=FAST,
        standoff=3e-3,
        start_distance=0.015,
        handeye_poses=10,
        handeye_frames=3,
        registration_frames=10,
        fiducials=4,
        max_time=8.0,
        budget=False,
        supervisor=SupervisorLimits(dwell_time=0.1),
    )
    base.update(kw)
    return TrialConfig(**base)


def test_drills_one_planned_implant_on_a_drifting_jaw_with_the_tracker_in_the_loop():
    trial = ClosedLoopTrial(config(budget=True))
    res = trial.run()
    states = [to for _, to, _ in res.transitions]
    assert states == ["approach", "align", "drill", "dwell", "retract", "done"], res.transitions
    assert res.completed and not res.faults
    dev = res.deviation
    assert dev is not None
    # measured from the TRUE tip path in the moving jaw's ct frame
    assert dev.entry < 0.35e-3
    assert dev.apex < 0.4e-3
    assert dev.angle < math.radians(1.5)
    assert abs(dev.depth) < 0.35e-3
    assert not dev.depth_stop_violation
    # every camera frame came through the tracker (60 Hz); calibrations were estimated
    assert res.frames > 0.9 * 60 * res.sim_time
    assert 0 < res.handeye["T_base_cam_error_mm"] < 1.0
    assert 0 < res.registration["tre_entry_mm"] < 0.5
    assert {
        "tracking_apex_mm",
        "registration_apex_mm",
        "handeye_apex_mm",
        "control_apex_mm",
    } <= set(res.budget)


def test_stale_patient_tracking_holds_the_arm_within_one_tick():
    """The patient marker is occluded mid-drill: the tick its pose becomes older than the stale
    time (50 ms) the supervisor holds and the arm stops within its acceleration limits."""
    trial = ClosedLoopTrial(config())
    try:
        trial.prepare()
        sup = trial.supervisor
        t_drill = None
        while t_drill is None or trial.scene.world.t < t_drill + 0.3:
            lg = trial.tick()
            if t_drill is None and lg.state is State.DRILL:
                t_drill = lg.t
            assert lg.t < trial.t_loop0 + 5.0, "never drilled"
        t_occ = trial.scene.world.t
        trial.scene.feed.occlusions.append(Occlusion(t_occ, t_occ + 10.0, "patient"))
        logs, tips = [], []
        for _ in range(200):
            logs.append(trial.tick())
            tips.append(trial.model.p_tip.copy())
        tracked = trial.tracked
        # the last patient pose was exposed before the occlusion; stale 50 ms after it
        last = tracked.patient_time
        assert last < t_occ
        first_stale = next(i for i, lg in enumerate(logs) if lg.t - last > sup.config.stale_time)
        assert logs[first_stale].state is State.HOLD
        assert all(lg.state is State.DRILL for lg in logs[:first_stale])
        # a stop within the acceleration limits (no velocity step), at rest within 5 ticks
        a_dt = trial.model.a_max * trial.scene.world.dt
        stop = logs[first_stale - 1 :]
        assert all(np.all(np.abs(b.dq - a.dq) <= a_dt + 1e-12) for a, b in itertools.pairwise(stop))
        assert all(not np.any(lg.dq) for lg in logs[first_stale + 5 :])
        hold = next(tr for tr in sup.transitions if tr.to_state is State.HOLD)
        assert hold.t == pytest.approx(logs[first_stale].t)
        assert "stale tracking" in hold.cause
        # the arm stands still from then on (servo tracking of zero velocity)
        moved = np.linalg.norm(np.array(tips[first_stale + 5 :]) - tips[first_stale + 5], axis=1)
        assert moved.max() < 2e-5
    finally:
        trial.close()


def test_depth_stop_holds_under_injected_depth_noise():
    """Gaussian noise (σ 0.04 mm, new each camera frame) on the tracked depth the stop sees:
    with a margin covering it, the TRUE depth stays within plan + 0.1 mm (half the campaign's
    0.2 mm allowance: without the error model's other sources the stop holds tighter)."""
    noise = 0.04e-3
    trial = ClosedLoopTrial(
        config(seed=8, tracking=TrackingConfig(depth_noise=noise), depth_margin=4 * noise)
    )
    res = trial.run()
    assert res.completed, res.transitions
    dev = res.deviation
    assert dev is not None and not dev.depth_stop_violation
    assert dev.achieved_depth <= DEPTH + DEPTH_STOP_TOLERANCE / 2
    assert dev.achieved_depth > DEPTH - 0.5e-3  # it did drill to the stop


def test_a_plan_out_of_reach_is_refused_before_any_motion():
    imp = shallow_implant()
    far = Implant.from_axis(
        imp.site, imp.entry + np.array([0.0, 0.6, 0.0]), imp.axis, imp.length, imp.diameter, DEPTH
    )
    trial = ClosedLoopTrial(config(implant=far))
    try:
        with pytest.raises(ReachabilityError, match="reachable workspace"):
            trial.prepare()
        assert trial.loop is None  # the drilling loop was never built
    finally:
        trial.close()


def test_a_trials_jerk_is_superposed_on_the_patient_motion():
    """``TrialConfig.jerk`` (a :class:`Jerk`, ``t0`` after the loop starts [s]) moves the
    simulated jaw by exactly that displacement on top of its own motion."""
    disp = (0.0, 1.0e-3, -0.5e-3)
    trial = ClosedLoopTrial(config(jerk=Jerk(0.3, disp, duration=0.1)))
    try:
        trial.prepare()
        jm = trial.scene.world.jaw_motion.motion
        t0 = trial.t_loop0
        still = DRIFT  # the trial's own motion, without the jerk
        for t, frac in ((t0 + 0.25, 0.0), (t0 + 0.35, 0.5), (t0 + 1.0, 1.0)):
            moved = jm.T_world_jaw(t)[:3, 3] - still.T_world_jaw(t)[:3, 3]
            np.testing.assert_allclose(moved, frac * np.asarray(disp), atol=1e-12)
    finally:
        trial.close()
