"""robot.monitors: each monitor on synthetic signals with known answers; the stale threshold."""

import math

import numpy as np
import pytest

from planning.errors import InputError
from planning.se3 import from_rotvec
from robot.monitors import (
    CameraPoseMonitor,
    PatientJerkMonitor,
    ToolTipMonitor,
    stale_threshold,
)
from robot.supervisor import Observation, State, Supervisor, SupervisorConfig, SupervisorLimits

P_MARKER = np.array([0.0, 0.0, 0.65])  # the tool marker 0.65 m in front of the camera


def settled_camera_monitor(T):
    mon = CameraPoseMonitor()
    for k in range(10):
        assert mon.update(k / 60, T, P_MARKER).ok
    return mon


def test_a_camera_step_across_the_ray_holds_in_one_frame_and_latches_in_two():
    T = np.eye(4)
    mon = settled_camera_monitor(T)
    bumped = T.copy()
    bumped[0, 3] = 3e-4  # 0.3 mm across the ray (x ⟂ the ray along z)
    r = mon.update(1.0, bumped, P_MARKER)
    assert not r.ok and not r.latched and r.value == pytest.approx(3e-4)
    assert not mon.ok
    r = mon.update(1.02, bumped, P_MARKER)
    assert r.latched and mon.latched and not mon.ok
    assert mon.update(1.04, T, P_MARKER).latched  # the camera back: still latched
    mon.reregister(bumped)
    assert mon.ok and mon.update(1.06, bumped, P_MARKER).ok


def test_a_small_rotation_is_seen_through_the_marker_it_moves():
    """0.05° about x moves the marker 0.65 m away by 0.65·0.05·π/180 = 0.567 mm across."""
    mon = settled_camera_monitor(np.eye(4))
    r = mon.update(1.0, from_rotvec((math.radians(0.05), 0.0, 0.0)), P_MARKER)
    assert not r.ok and r.value == pytest.approx(0.65 * math.radians(0.05), rel=1e-3)


def test_a_single_outlier_along_the_ray_is_tolerated():
    """Noise is larger along the ray: 1 mm along it passes, and the reference is unchanged."""
    mon = settled_camera_monitor(np.eye(4))
    T = np.eye(4)
    T[2, 3] = 1e-3
    r = mon.update(1.0, T, P_MARKER)
    assert r.ok and mon.components == pytest.approx((0.0, 1e-3), abs=1e-12)


def test_the_tool_tip_monitor_averages_noise_and_catches_a_persistent_offset():
    mon = ToolTipMonitor(threshold=7.5e-4, window=4)
    kin = np.zeros(3)
    for k in range(8):  # ±1.4 mm alternating: zero mean
        assert mon.update(k, np.array([1.4e-3 * (-1) ** k, 0.0, 0.0]), kin).ok
    mon.reset()
    results = [mon.update(k, np.array([0.0, 1e-3, 0.0]), kin) for k in range(4)]
    assert [r.ok for r in results] == [True, True, True, False]
    assert results[-1].value == pytest.approx(1e-3)


def test_the_jerk_monitor_measures_the_acceleration():
    """p = ½ a t² with a = (0.6, 0, 0.8) m/s²: |a| = 1 exactly; a constant velocity: 0."""
    mon = PatientJerkMonitor(threshold=0.8, window=9)
    a = np.array([0.6, 0.0, 0.8])
    for k in range(9):
        t = k / 60
        r = mon.update(t, 0.5 * a * t * t + 0.01 * t)
    assert r.value == pytest.approx(1.0, rel=1e-6) and not r.ok
    mon.reset()
    for k in range(9):
        r = mon.update(k / 60, np.array([1e-3, 2e-3, 0.0]) * k)
    assert r.value == pytest.approx(0.0, abs=1e-9) and r.ok


def test_stale_threshold_from_latency_and_period():
    assert stale_threshold(0.020, 1 / 60) == pytest.approx(0.020 + 2 / 60 + 0.005)
    assert stale_threshold(0.020, 1 / 60, missed_frames=0, margin=0.0) == pytest.approx(
        0.020 + 1 / 60
    )
    assert SupervisorLimits().stale_time == pytest.approx(0.0583333, abs=1e-6)
    assert SupervisorLimits.for_tracker(0.01, 0.01, dwell_time=0.2).stale_time == pytest.approx(
        0.035
    )
    with pytest.raises(InputError, match="latency"):
        stale_threshold(-0.01, 1 / 60)
    with pytest.raises(InputError, match="period"):
        stale_threshold(0.02, 0.0)
    with pytest.raises(InputError, match="missed_frames"):
        stale_threshold(0.02, 1 / 60, missed_frames=-1)
    with pytest.raises(InputError, match="margin"):
        stale_threshold(0.02, 1 / 60, margin=math.nan)


def test_bad_monitor_settings():
    with pytest.raises(InputError, match="position_threshold"):
        CameraPoseMonitor(position_threshold=0.0)
    with pytest.raises(InputError, match="window/confirm"):
        CameraPoseMonitor(confirm=0)
    with pytest.raises(InputError, match="window/confirm"):
        CameraPoseMonitor(window=0)
    with pytest.raises(InputError, match="window"):
        ToolTipMonitor(window=0)
    with pytest.raises(InputError, match="window"):
        PatientJerkMonitor(window=2)


def obs(t, **kw):
    return Observation(t, 0.0, 0.0, 0.0, 0.0, 1e-3, **kw)


def test_a_monitor_fault_holds_and_nothing_moves_until_it_clears():
    sup = Supervisor(SupervisorConfig(planned_depth=0.008))
    sup.state = State.DRILL
    sup.step(obs(0.0, monitor_ok=False, monitor_text="camera_pose: latched"))
    assert sup.state is State.HOLD and "camera_pose" in sup.hold_cause
    for k in range(1, 2000):  # 2 s: no resume, no retract, no fault
        sup.step(obs(k * 1e-3, monitor_ok=False))
    assert sup.state is State.HOLD
    t = 2.0
    while sup.state is State.HOLD and t < 2.1:
        sup.step(obs(t))
        t += 1e-3
    assert sup.state is State.DRILL  # resumed once cleared (re-registered)
