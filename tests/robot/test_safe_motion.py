"""robot.safe_motion: the acceleration-limited stop and the retract axis (known answers)."""

import numpy as np
import pytest

from planning.se3 import from_rotvec, invert
from robot.safe_motion import PatientHold, retract_axis, stop_velocity
from robot.target import PathTarget


def test_a_stop_scales_all_joints_by_one_factor_within_the_acceleration_limit():
    a, dt = np.array([10.0, 20.0, 10.0]), 1e-3
    dq = np.array([0.05, -0.04, 0.0])
    nxt = stop_velocity(dq, a, dt)
    # joint 0 limits: a·dt / |dq| = 0.01 / 0.05 = 0.2 (joint 1: 0.02 / 0.04 = 0.5)
    assert nxt == pytest.approx(0.8 * dq)
    assert np.all(np.abs(nxt - dq) <= a * dt + 1e-15)
    # direction kept: parallel to dq
    assert np.cross(nxt, dq) == pytest.approx(np.zeros(3), abs=1e-15)


def test_a_stop_reaches_rest_in_max_v_over_a():
    a, dt = np.array([10.0, 10.0]), 1e-3
    dq = np.array([0.05, 0.01])
    ticks = 0
    while np.any(dq):
        dq = stop_velocity(dq, a, dt)
        ticks += 1
    assert ticks == 5  # 0.05 rad/s at 10 rad/s²: 5 ms
    assert not np.any(stop_velocity(np.zeros(2), a, dt))


def test_the_retract_axis_is_the_drill_axis_through_the_tip():
    p, z = np.array([0.1, 0.2, 0.3]), np.array([0.0, 0.6, -0.8])
    T = retract_axis(p, 2.0 * z)  # not necessarily unit
    assert T[:3, 3] == pytest.approx(p)
    assert T[:3, 2] == pytest.approx(z)
    assert T[:3, :3].T @ T[:3, :3] == pytest.approx(np.eye(3), abs=1e-12)


def test_a_patient_hold_keeps_the_tip_pose_fixed_in_the_moving_path_frame():
    axis = PathTarget(from_rotvec((0.1, 0.0, 0.0)))
    T_tip = from_rotvec((0.0, 0.05, 0.0))
    T_tip[:3, 3] = (1e-3, 0.0, -2e-3)
    hold = PatientHold()
    ht = hold.follow(axis, T_tip)
    np.testing.assert_allclose(ht.T_base_path, T_tip, atol=1e-12)  # anchored at the tip
    moved = from_rotvec((0.1, 0.02, 0.0))
    moved[:3, 3] = (2e-3, -1e-3, 0.5e-3)
    axis.set(moved, velocity=(0.01, 0.0, 0.0), angular_velocity=(0.0, 0.0, 0.5))
    ht = hold.follow(axis, np.eye(4))  # active: the new tip pose is ignored
    rel0 = invert(from_rotvec((0.1, 0.0, 0.0))) @ T_tip
    np.testing.assert_allclose(invert(moved) @ ht.T_base_path, rel0, atol=1e-12)
    np.testing.assert_allclose(ht.v_f, axis.point_velocity(ht.origin), atol=1e-12)
    hold.release()
    np.testing.assert_allclose(hold.follow(axis, np.eye(4)).T_base_path, np.eye(4), atol=1e-12)
