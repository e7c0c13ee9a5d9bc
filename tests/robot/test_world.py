"""PyBullet world: jaw motion, link frames vs COM, drive modes, backend seam, layout, and the
arm stopping within one control tick when the supervisor holds."""

import math

import numpy as np
import pytest

from navigation.sim.patient_motion import CompositeMotion, Drift, Jerk
from planning.errors import GeometryError, InputError
from planning.se3 import angle_between, frame_from_z, invert
from robot.backend import RobotBackend
from robot.controller import make_drill_qp
from robot.model import RobotModel
from robot.sim.layout import Q_READY, default_layout, look_at
from robot.sim.world import PyBulletBackend, World, _pos_quat
from robot.supervisor import Observation, State, Supervisor, SupervisorConfig


def test_quaternion_conversion_matches_pybullet():
    import pybullet as p

    rng = np.random.default_rng(0)
    for _ in range(20):
        from planning.se3 import random_transform

        T = random_transform(rng)
        _, quat = _pos_quat(T)
        R = np.array(p.getMatrixFromQuaternion(quat)).reshape(3, 3)
        assert np.allclose(R, T[:3, :3], atol=1e-12)


def test_world_moves_the_jaw_and_reports_link_frames():
    motion = CompositeMotion(Drift(velocity=(2e-4, 0, 0)), Jerk(0.05, (0, 1e-3, 0)))
    with World(jaw_motion=motion, mode="kinematic") as world:
        T0 = world.jaw_pose("jaw")
        assert np.allclose(T0, world.layout.T_base_jaw, atol=1e-6)
        world.step(200)
        assert world.t == pytest.approx(0.2)
        T1 = world.jaw_pose("jaw")
        assert np.allclose(T1[:3, 3] - T0[:3, 3], (4e-5, 1e-3, 0), atol=1e-6)
        # the patient marker rides on the jaw: its pose in the jaw frame is constant
        assert np.allclose(
            invert(T0) @ world.layout.T_base_jaw @ invert(world.layout.T_base_jaw) @ T0, np.eye(4)
        )
        rel0 = invert(world.jaw_pose("jaw")) @ world.jaw_pose("patient")
        assert np.linalg.norm(rel0[:3, 3] - (0.025, 0.048, 0.018)) < 1e-6
        with pytest.raises(InputError, match="jaw link"):
            world.jaw_pose("maxilla")
        with pytest.raises(InputError, match="mode"):
            World(mode="torque")
        with pytest.raises(InputError, match="jaw_motion"):
            World(jaw_motion="breathing")


@pytest.mark.parametrize("mode", ["servo", "velocity", "kinematic"])
def test_drive_modes_track_a_velocity_command(mode):
    dq = np.array([0.02, -0.01, 0.015, 0.02, -0.02, 0.01, 0.04])
    with World(mode=mode) as world:
        backend = PyBulletBackend(world)
        assert isinstance(backend, RobotBackend)
        q0 = backend.read_joints().q
        for _ in range(500):
            backend.command_velocity(dq)
            backend.step()
        js = backend.read_joints()
    err = np.max(np.abs(js.q - (q0 + 0.5 * dq)))
    tol = {"servo": 1e-4, "velocity": 2e-3, "kinematic": 1e-12}[mode]
    assert err < tol
    assert js.t == pytest.approx(0.5)


def test_non_finite_command_is_a_hold():
    with World(mode="kinematic") as world:
        world.command_velocity(np.full(7, np.nan))
        q0 = world.joint_state().q
        world.step(10)
        assert np.allclose(world.joint_state().q, q0)


def test_layout_is_a_plausible_dental_chair():
    lay = default_layout()
    jaw, cam = lay.T_base_jaw[:3, 3], lay.T_base_cam[:3, 3]
    assert 0.5 <= np.linalg.norm(jaw[:2]) <= 0.6  # jaw 0.5–0.6 m in front of the base
    assert 0.5 <= np.linalg.norm(cam - jaw) <= 0.8  # camera 0.5–0.8 m from the work area
    view = lay.T_base_cam[:3, 2]
    assert math.degrees(angle_between(view, jaw - cam)) < 5.0  # looking at it
    assert lay.T_base_cam[:3, 1] @ np.array([0, 0, 1.0]) < 0  # image y points down
    model = RobotModel()
    model.update(lay.q_ready)
    assert not model.limit_violations(lay.q_ready)
    assert model.R_tip[:, 2] @ np.array([0, 0, -1.0]) > 0.999  # drill pointing down
    assert np.linalg.norm(model.p_tip - jaw - np.array([0.0, 0.0, 0.01])) < 1e-3
    with pytest.raises(GeometryError, match="target"):
        look_at((0, 0, 0), (0, 0, 0))


def test_stale_tracking_stops_the_arm_within_one_tick():
    """Drilling at 2 mm/s in PyBullet; the tool marker goes stale: the supervisor holds on
    that very tick (zero command), and the TRUE tip travels no more than one tick of feed
    afterwards (the joint servos' one-period lag)."""
    model = RobotModel()
    cfg = SupervisorConfig(planned_depth=0.010)
    feed = 0.002
    with World(mode="servo") as world:
        backend = PyBulletBackend(world)
        js = backend.read_joints()
        model.update(js.q)
        z = model.R_tip[:, 2]
        T_path = frame_from_z(z, model.p_tip)
        qp = make_drill_qp(model, cfg.planned_depth, Q_READY, T_base_path=T_path)
        sup = Supervisor(cfg, state=State.DRILL)
        dq, d_ref, tips = np.zeros(7), 0.0, []
        for k in range(400):
            js = backend.read_joints()
            stale = k >= 300
            d_ref += feed * world.dt
            qp.target.set(depth_ref=d_ref, depth_rate=feed)
            model.update(js.q)
            x, y, d = qp.target.offsets(model.p_tip)
            cmd = sup.step(
                Observation(js.t, 0.06 if stale else 0.02, 0.02, math.hypot(x, y), 0.0, d)
            )
            dq = np.zeros(7) if cmd.hold else qp.controller.solve(model, js.dq).dq
            if k == 300:
                assert cmd.state is State.HOLD and not np.any(dq)
            backend.command_velocity(dq)
            backend.step()
            tips.append(world.link_pose("tip")[:3, 3])
    depth = (np.array(tips) - T_path[:3, 3]) @ z
    assert depth[299] - depth[250] > 0.8 * feed * 0.049  # it was feeding
    after = depth[300:] - depth[299]  # travel after the hold command
    assert np.max(np.abs(after)) <= 1.5 * feed * world.dt  # ≤ one tick of feed
    assert abs(depth[-1] - depth[-2]) < 1e-8  # and still
