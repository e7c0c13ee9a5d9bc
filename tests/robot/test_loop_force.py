"""The drilling loop with the flange's force/torque sensor (PyBullet, a tracker lagging 50 ms):
bone jerked onto the bur retracts at once and stays short of the plan; a collision in air holds
relative to the moving patient; the depth stop leads by the patient's axial velocity."""

import numpy as np

from navigation.sim.jaw_motion import Jerk
from navigation.sim.patient_motion import Drift
from planning.se3 import invert
from robot.controller import make_drill_qp
from robot.force_monitor import ForceMonitor, ForceSource, WrenchReading
from robot.loop import AxisSource, DrillLoop, LinearFeed
from robot.model import RobotModel
from robot.sim.drilling_load import DrillingLoad
from robot.sim.ft_sensor import ForceSensorSpec, SimForceSensor
from robot.sim.ground_truth_axis import GroundTruthAxis
from robot.sim.world import PyBulletBackend, World
from robot.supervisor import Cause, State, Supervisor, SupervisorConfig
from tests.robot.test_loop import PLANNED, T_jaw_path

FEED = 5e-3


class Lagging(AxisSource):
    """The TRUE axis as it was ``lag`` [s] ago, its velocity from the same lagged truth (a
    tracker's latency and filter), always reported fresh."""

    def __init__(self, world, lag=0.05):
        self.truth = GroundTruthAxis(world, T_jaw_path())
        self.lag, self.hist = lag, []

    def estimate(self, t, q):
        self.hist.append((t, self.truth.estimate(t, q)))
        while len(self.hist) > 1 and self.hist[1][0] <= t - self.lag:
            self.hist.pop(0)
        return self.hist[0][1]


class Superposed:
    def __init__(self, base, jerk):
        self.base, self.jerk = base, jerk

    def T_world_jaw(self, t):
        T = np.array(self.base.T_world_jaw(t), dtype=float)
        T[:3, 3] += np.asarray(self.jerk.displacement) * self.jerk.ramp(t)
        return T

    def __getattr__(self, name):
        return getattr(self.base, name)


def make(world, source, force=None, lead=0.0):
    model = RobotModel()
    qp = make_drill_qp(model, PLANNED, world.layout.q_ready)
    sup = Supervisor(SupervisorConfig(planned_depth=PLANNED, dwell_time=0.2))
    loop = DrillLoop(PyBulletBackend(world), model, qp, sup, source, LinearFeed(FEED), 0.01,
                     force_monitor=force, depth_lead_time=lead)  # fmt: skip
    return loop, sup


def true_tip(world):
    return (invert(world.T_base_jaw @ T_jaw_path()) @ world.link_pose("tip"))[:3, 3]


def drill_into_a_jerk(with_sensor, lead=0.0, duration=0.06):
    """Drill; 5 mm deep the jaw jerks 3 mm along the axis onto the bur in 60 ms (80 mm/s
    peak).  Returns the supervisor, the deepest TRUE depth and the onset."""
    with World() as world:
        load = DrillingLoad(0.0, thrust=15.0, feed_rate=FEED)
        Tp = T_jaw_path()
        sensor = SimForceSensor(
            ForceSensorSpec(), seed=1,
            probe=lambda: (load.force, world.link_pose("flange"), world.link_pose("tip")[:3, 3],
                           load.depth > 0),
        )  # fmt: skip
        fm = ForceMonitor(sensor) if with_sensor else None
        loop, sup = make(world, Lagging(world), fm, lead)
        sup.start(0.0)
        onset, deepest = None, -1.0
        for _ in range(8000):
            T_base_path = world.T_base_jaw @ Tp
            load.apply(world, T_base_path, np.zeros(3), np.array([0.0, 0.0, 1.0]),
                       sup.state is State.DRILL)  # fmt: skip
            loop.tick()
            tip = true_tip(world)
            deepest = max(deepest, tip[2])
            if onset is None and sup.state is State.DRILL and tip[2] > 5e-3:
                onset = world.t
                R_world_base = invert(world.layout.T_base_jaw)[:3, :3]
                disp = R_world_base @ -T_base_path[:3, 2] * 3e-3
                world.jaw_motion = Superposed(
                    world.jaw_motion, Jerk(onset, disp, duration=duration)
                )
            if sup.state in (State.DONE, State.FAULT):
                break
    return sup, deepest, onset


def test_bone_jerked_onto_the_bur_retracts_at_once_and_stays_short_of_the_plan():
    sup, deepest, onset = drill_into_a_jerk(with_sensor=True)
    retract = next(tr for tr in sup.transitions if tr.to_state is State.RETRACT)
    assert retract.reason.cause is Cause.FORCE
    assert retract.t - onset < 0.015  # within 15 ms of the onset (the tracker lags 50)
    assert deepest <= PLANNED
    _, deepest_blind, _ = drill_into_a_jerk(with_sensor=False)
    assert deepest_blind > PLANNED + 2e-4  # without the sensor: past the plan


def test_the_depth_stop_leads_by_the_patients_axial_velocity():
    """No sensor, a slower push (3 mm in 0.6 s): the lagged tracker's velocity × 0.06 s brings
    the stop earlier — the TRUE tip's deepest point 0.2 mm shallower."""
    _, blind, _ = drill_into_a_jerk(with_sensor=False, duration=0.6)
    _, led, _ = drill_into_a_jerk(with_sensor=False, lead=0.06, duration=0.6)
    assert led < blind - 1.5e-4


class Collision(ForceSource):
    """0.5 N of noise-free bias, 20 N sideways between ``t0`` and ``t1``."""

    def __init__(self, t0, t1):
        self.t0, self.t1 = t0, t1

    @property
    def period(self):
        return 1e-3

    def read(self, t):
        F = np.array([0.5, 0.0, 0.0])
        if self.t0 <= t < self.t1:
            F = F + np.array([0.0, 20.0, 0.0])
        return WrenchReading(t, F, np.zeros(3))


def test_a_collision_in_air_holds_relative_to_the_moving_patient():
    """Aligned above the entry, a lateral force holds; the jaw drifts 4 mm/s meanwhile and the
    TRUE tip stays put relative to it (the hold follows the patient), then resumes."""
    with World(jaw_motion=Drift((4e-3, 0.0, 0.0))) as world:
        loop, sup = make(world, GroundTruthAxis(world, T_jaw_path()), None)
        sup.start(0.0)
        while sup.state is not State.ALIGN:
            loop.tick()
        t0 = world.t + 0.1
        loop.force_monitor = ForceMonitor(Collision(t0, t0 + 0.5))
        rel, base = [], []
        for _ in range(3000):
            lg = loop.tick()
            if lg.state is State.HOLD:
                rel.append(true_tip(world))
                base.append(world.link_pose("tip")[:3, 3])
            if sup.state is State.DRILL:
                break
    hold = next(tr for tr in sup.transitions if tr.to_state is State.HOLD)
    assert hold.reason.cause is Cause.FORCE and 0.0 <= hold.t - t0 <= 5e-3
    assert sup.state is State.DRILL  # resumed
    rel, base = np.array(rel[100:]), np.array(base[100:])  # after the first 0.1 s
    assert np.linalg.norm(base[-1] - base[0]) > 1e-3  # it moved with the jaw …
    assert np.max(np.linalg.norm(rel - rel[0], axis=1)) < 1e-4  # … not relative to it
    assert loop.follow_ticks > 300
