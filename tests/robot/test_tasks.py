"""QP tasks: Jacobians vs finite differences (pin.integrate), known answers, roll freedom."""

import math

import numpy as np
import pinocchio as pin
import pytest

from planning.errors import InputError, ShapeError
from planning.se3 import angle_between, frame_from_z, from_rotvec
from robot.model import RobotModel
from robot.target import PathTarget
from robot.tasks import (
    AxisAlignmentTask,
    DampingTask,
    DepthTask,
    LateralTask,
    PostureTask,
)
from robot.tasks.axis_alignment import axis_error_terms


@pytest.fixture
def model():
    """A fresh model per test (its per-tick state is the test's own)."""
    return RobotModel()


def random_setup(model, rng, tilt=0.6):
    q = model.random_configuration(rng, margin=0.2)
    model.update(q)
    z = from_rotvec(rng.normal(scale=tilt, size=3))[:3, :3] @ model.R_tip[:, 2]
    T = frame_from_z(z, model.p_tip + rng.normal(scale=0.01, size=3), hint=rng.normal(size=3))
    return q, PathTarget(T, depth_ref=rng.uniform(-0.01, 0.01), depth_rate=0.002)


def fd_jacobian(model, task, q, eps=1e-7):
    cols = []
    for i in range(model.nv):
        d = np.zeros(model.nv)
        d[i] = eps
        model.update(pin.integrate(model.model, q, d))
        ep = task.error(model)
        model.update(pin.integrate(model.model, q, -d))
        em = task.error(model)
        cols.append((ep - em) / (2 * eps))
    model.update(q)
    return np.column_stack(cols)


@pytest.mark.parametrize("kind", ["lateral", "axis", "depth", "posture"])
def test_jacobian_matches_finite_differences(model, kind):
    rng = np.random.default_rng({"lateral": 1, "axis": 2, "depth": 3, "posture": 4}[kind])
    for _ in range(6):
        q, target = random_setup(model, rng)
        make = {
            "lateral": LateralTask,
            "axis": AxisAlignmentTask,
            "depth": DepthTask,
            "posture": lambda _: PostureTask(model.neutral()),
        }[kind]
        task = make(target)
        J = task.jacobian(model)
        assert J.shape == (task.dim, model.nv)
        assert np.max(np.abs(J - fd_jacobian(model, task, q))) < 1e-6
        # the controller's in-place fill gives the same J and rate
        J_out, r_out = np.zeros_like(J), np.zeros(task.dim)
        task.fill(model, J_out, r_out)
        assert np.allclose(J_out, J) and np.allclose(r_out, task.rate(model))


def test_axis_jacobian_near_alignment_and_large_angles(model):
    rng = np.random.default_rng(5)
    for tilt in (1e-12, 1e-5, 2.5):  # the small-angle branch, tiny angles, ~140°
        q = model.random_configuration(rng, margin=0.2)
        model.update(q)
        axis = rng.normal(size=3)
        axis -= (axis @ model.R_tip[:, 2]) * model.R_tip[:, 2]
        axis *= tilt / np.linalg.norm(axis)
        z = from_rotvec(axis)[:3, :3] @ model.R_tip[:, 2]
        target = PathTarget(frame_from_z(z, model.p_tip))
        task = AxisAlignmentTask(target)
        assert np.max(np.abs(task.jacobian(model) - fd_jacobian(model, task, q))) < 2e-6
        assert np.linalg.norm(task.error(model)) == pytest.approx(tilt, rel=1e-6, abs=1e-12)


def test_known_answers(model):
    q = model.neutral()
    model.update(q)
    R = model.R_tip.copy()
    offset = R @ np.array([0.003, -0.004, 0.0])  # 5 mm sideways in the tip frame
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = model.p_tip - offset - 0.002 * R[:, 2]  # entry 2 mm "above" the tip
    target = PathTarget(T, depth_ref=0.0)
    lat = LateralTask(target)
    assert np.allclose(lat.error(model), [0.003, -0.004], atol=1e-12)
    assert np.linalg.norm(lat.error(model)) == pytest.approx(0.005)
    assert DepthTask(target).error(model)[0] == pytest.approx(0.002)
    assert np.allclose(AxisAlignmentTask(target).error(model), 0.0, atol=1e-12)


def test_axis_error_is_the_angle_and_roll_is_free(model):
    rng = np.random.default_rng(11)
    _, target = random_setup(model, rng)
    task = AxisAlignmentTask(target)
    e = task.error(model)
    assert np.linalg.norm(e) == pytest.approx(angle_between(model.R_tip[:, 2], target.z))
    # a pure rotation about the drill axis leaves the error unchanged (first order: J·dq = 0)
    J_ang = model.J_ang
    dq_roll = np.linalg.pinv(J_ang) @ model.R_tip[:, 2]
    assert np.allclose(J_ang @ dq_roll, model.R_tip[:, 2], atol=1e-9)
    assert np.max(np.abs(task.jacobian(model) @ dq_roll)) < 1e-9
    # ... while a tilt does change it
    perp = np.cross(model.R_tip[:, 2], target.z)
    assert np.linalg.norm(task.jacobian(model) @ (np.linalg.pinv(J_ang) @ perp)) > 0.1


def test_anti_aligned_axis_is_not_a_zero_of_the_error():
    z = (0.0, 0.0, 1.0)
    ex, ey, PM, theta = axis_error_terms((0.0, 0.0, -1.0), z, (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    assert theta == pytest.approx(math.pi)
    assert math.hypot(ex, ey) == pytest.approx(math.pi, rel=1e-6)
    assert all(math.isfinite(v) for v in PM)


def test_rate_saturation_and_feedforward(model):
    q = model.neutral()
    model.update(q)
    T = frame_from_z(model.R_tip[:, 2], model.p_tip + np.array([0.05, 0.0, 0.0]))
    target = PathTarget(T, depth_ref=0.0, depth_rate=0.003)
    lat = LateralTask(target, gain=20.0, max_rate=0.05)
    assert np.linalg.norm(lat.rate(model)) == pytest.approx(0.05)
    dep = DepthTask(target, gain=20.0, max_rate=None)
    expected = 20.0 * dep.error(model)[0] - 0.003
    assert dep.rate(model)[0] == pytest.approx(expected)


def test_damping_and_posture(model):
    q = model.neutral() + 0.1
    model.update(q)
    damp = DampingTask(model.nv, weight=0.5)
    dq = np.arange(model.nv, dtype=float)
    assert damp.cost(model, dq) == pytest.approx(0.5 * dq @ dq)
    assert np.allclose(damp.jacobian(model), np.eye(model.nv))
    post = PostureTask(model.neutral(), gain=3.0)
    assert np.allclose(post.rate(model), 3.0 * 0.1)


def test_bad_parameters():
    target = PathTarget()
    with pytest.raises(InputError, match=r"lateral\.gain"):
        LateralTask(target, gain=-1.0)
    with pytest.raises(InputError, match=r"axis_alignment\.weight"):
        AxisAlignmentTask(target, weight=[1.0, 0.0])
    with pytest.raises(ShapeError, match="q_ref"):
        PostureTask(np.array([0.0, np.nan]))
    with pytest.raises(InputError, match="depth_ref"):
        target.set(depth_ref=float("nan"))


def test_target_deviations_are_the_guidance_figures():
    rng = np.random.default_rng(8)
    for _ in range(10):
        T = frame_from_z(rng.normal(size=3), rng.normal(size=3) * 0.1)
        target = PathTarget(T)
        p_path = rng.normal(size=3) * 0.01
        p = T[:3, :3] @ p_path + T[:3, 3]
        z_tip = from_rotvec(rng.normal(scale=0.3, size=3))[:3, :3] @ T[:3, 2]
        lateral, angle, depth = target.deviations(p, z_tip)
        assert lateral == pytest.approx(np.hypot(*p_path[:2]))
        assert depth == pytest.approx(p_path[2]) == pytest.approx(target.depth_of(p))
        assert angle == pytest.approx(angle_between(z_tip, T[:3, 2]))
        assert np.allclose(target.tip_in_path(p), p_path)
