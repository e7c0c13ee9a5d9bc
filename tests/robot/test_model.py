"""RobotModel: URDF validation, Pinocchio FK vs PyBullet, frame Jacobians vs finite
differences."""

import re

import numpy as np
import pinocchio as pin
import pytest

from planning.errors import (
    FileAccessError,
    FileFormatError,
    InputError,
    RobotModelError,
    ShapeError,
    TransformError,
)
from robot.model import DEFAULT_URDF, EXPECTED_FRAMES, RobotModel, validate_urdf
from robot.sim.world import World

URDF_TEXT = DEFAULT_URDF.read_text()


@pytest.fixture
def model():
    """A fresh model per test (its per-tick state is the test's own)."""
    return RobotModel()


def write(tmp_path, text, name="arm.urdf"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_shipped_urdf_has_frames_limits_and_inertials(model):
    assert model.nv == 7 and model.joint_names == tuple(f"joint{i}" for i in range(1, 8))
    for name in EXPECTED_FRAMES:
        assert model.model.existFrame(name)
    # Panda joint 4 range and the velocity / torque limits come from the URDF
    assert model.q_min[3] == pytest.approx(-3.0718) and model.q_max[3] == pytest.approx(-0.0698)
    assert np.all(model.v_max > 2.0) and np.all(model.tau_max >= 12.0)
    assert model.a_max[1] == 7.5  # Panda joint 2 acceleration limit
    n_links = len(re.findall(r"<link ", URDF_TEXT))
    assert len(re.findall(r"<inertial>", URDF_TEXT)) == n_links
    # every link has positive mass in the Pinocchio model
    assert all(inertia.mass > 0 for inertia in model.model.inertias[1:])


def test_missing_frame_is_named(tmp_path):
    text = URDF_TEXT.replace('<link name="tool">', '<link name="marker_mount">').replace(
        '<child link="tool"/>', '<child link="marker_mount"/>'
    )
    with pytest.raises(RobotModelError, match=r"frame 'tool'.*missing"):
        RobotModel(write(tmp_path, text))


def test_missing_limit_is_named(tmp_path):
    text = re.sub(r'(<joint name="joint3".*?)<limit [^>]*/>', r"\1", URDF_TEXT, count=1, flags=re.S)
    # neither the URDF nor the arm config gives it: InputError naming the joint, no default
    with pytest.raises(InputError, match=r"joint 'joint3' limit lower: got missing.*ArmConfig"):
        RobotModel(write(tmp_path, text))


def test_missing_velocity_limit_is_named(tmp_path):
    text = URDF_TEXT.replace(
        '<limit lower="-0.0175" upper="3.7525" velocity="2.61" effort="12"/>',
        '<limit lower="-0.0175" upper="3.7525" effort="12"/>',
    )
    with pytest.raises(InputError, match="joint 'joint6' limit velocity: got missing"):
        validate_urdf(write(tmp_path, text))


def test_continuous_joint_and_inverted_limits_refused(tmp_path):
    text = URDF_TEXT.replace(
        '<joint name="joint7" type="revolute">', '<joint name="joint7" type="continuous">'
    )
    with pytest.raises(RobotModelError, match="joint 'joint7' type: got continuous"):
        validate_urdf(write(tmp_path, text))
    text = URDF_TEXT.replace('lower="-1.7628" upper="1.7628"', 'lower="1.7628" upper="-1.7628"')
    with pytest.raises(RobotModelError, match="joint 'joint2' limit lower/upper"):
        validate_urdf(write(tmp_path, text, "inv.urdf"))


def test_bad_files(tmp_path):
    with pytest.raises(FileAccessError, match="URDF not found"):
        RobotModel(tmp_path / "none.urdf")
    with pytest.raises(FileFormatError, match="not valid XML"):
        RobotModel(write(tmp_path, "<robot><link name='a'>"))


def test_bad_acceleration_limit_and_configuration(model):
    with pytest.raises(RobotModelError, match="acceleration_limit"):
        RobotModel(acceleration_limit=[1.0, 2.0])
    with pytest.raises(ShapeError, match="q: got"):
        model.check_configuration(np.zeros(6))
    with pytest.raises(RobotModelError, match="frame 'nozzle'"):
        model.frame_id("nozzle")
    assert model.limit_violations(model.q_max + 0.1) == list(model.joint_names)


def test_fk_agrees_with_pybullet(model):
    """Pinocchio and PyBullet load the same URDF: link frames agree to 1e-6 m."""
    rng = np.random.default_rng(7)
    frames = ["flange", "tool", "tip", "handpiece", *[f"link{i}" for i in range(1, 8)]]
    with World(mode="kinematic", gravity=False) as world:
        worst_p, worst_R = 0.0, 0.0
        for _ in range(40):
            q = model.random_configuration(rng)
            world.reset_joints(q)
            model.update(q)
            for name in frames:
                T_pb, T_pin = world.link_pose(name), model.placement(name)
                worst_p = max(worst_p, float(np.max(np.abs(T_pb[:3, 3] - T_pin[:3, 3]))))
                worst_R = max(worst_R, float(np.max(np.abs(T_pb[:3, :3] - T_pin[:3, :3]))))
            # the COM is not the link frame (getLinkState()[0] vs [4])
            assert np.linalg.norm(world.link_com("link4") - model.placement("link4")[:3, 3]) > 0.01
    assert worst_p < 1e-6 and worst_R < 1e-6


def test_tip_jacobian_matches_finite_differences(model):
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = model.random_configuration(rng)
        model.update(q)
        J = model.J_tip.copy()
        T0 = model.T_base_tip
        eps = 1e-7
        J_fd = np.zeros_like(J)
        for i in range(model.nv):
            d = np.zeros(model.nv)
            d[i] = eps
            T1 = model.forward(pin.integrate(model.model, q, d))
            J_fd[:3, i] = (T1[:3, 3] - T0[:3, 3]) / eps
            J_fd[3:, i] = pin.log3(T1[:3, :3] @ T0[:3, :3].T) / eps  # world-aligned ω
        assert np.max(np.abs(J - J_fd)) < 1e-5
        assert np.allclose(model.jacobian("tip"), J)


def test_update_is_one_pass_and_cached(model):
    q = model.neutral()
    model.update(q)
    ticks = model.ticks
    p = model.p_tip.copy()
    model.update(q + 0.1)
    assert model.ticks == ticks + 1
    assert not np.allclose(model.p_tip, p)
    assert np.allclose(model.T_base_tip[:3, 3], model.p_tip)
    D = model.limit_distance
    assert np.allclose(D[0], model.q_max - model.q) and np.allclose(D[1], model.q - model.q_min)


def test_per_tick_state_is_read_only_and_versioned(model):
    """Only ``update`` writes the state: ``q`` and the cached arrays are read-only views, and
    every update gets a new version."""
    q = model.neutral() + 0.1
    model.update(q)
    v = model.version
    for name in ("q", "J_tip", "J_lin", "J_ang", "limit_distance", "p_tip", "R_tip"):
        arr = getattr(model, name)
        assert not arr.flags.writeable, name
        with pytest.raises(ValueError):
            arr[...] = 0.0
    np.testing.assert_array_equal(model.q, q)
    model.update(q)
    assert model.version > v


def test_a_fork_has_its_own_state(model):
    q = model.neutral() + 0.05
    model.update(q)
    twin = model.fork()
    np.testing.assert_array_equal(twin.q, model.q)
    np.testing.assert_array_equal(twin.T_base_tip, model.T_base_tip)
    twin.update(q + 0.2)
    np.testing.assert_array_equal(model.q, q)  # the original is untouched
    assert not np.allclose(twin.p_tip, model.p_tip)
    assert twin.version != model.version and twin.nv == model.nv


def test_set_tip_places_a_calibrated_tip_on_the_flange():
    m = RobotModel()
    T = np.eye(4)
    T[:3, 3] = (0.01, -0.02, 0.3)
    m.set_tip(T)
    q = m.neutral()
    got = np.linalg.inv(m.forward(q, "flange")) @ m.forward(q, "tip")
    np.testing.assert_allclose(got, T, atol=1e-12)
    np.testing.assert_allclose(m.p_tip, m.forward(m.q, "tip")[:3, 3], atol=1e-12)
    bad = T.copy()
    bad[:3, :3] *= 2.0
    with pytest.raises(TransformError, match="T_flange_tip"):
        m.set_tip(bad)
