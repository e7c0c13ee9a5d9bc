"""trial_setup's derived settings: the stale time for the scene's camera, the depth lead."""

from types import SimpleNamespace

import pytest

from robot.sim.trial_setup import depth_lead_time, tracker_limits
from robot.supervisor import SupervisorLimits


def scene(fps, latency, jitter):
    return SimpleNamespace(feed=SimpleNamespace(period=1 / fps, latency=latency,
                                                latency_jitter=jitter))  # fmt: skip


def test_the_stale_time_is_derived_for_the_camera_in_use():
    """48 FPS, 20 ± 5 ms: 20 + 5 + 2 × 20.8 + 5 = 71.7 ms — one missed frame leaves a pose
    66.7 ms old (+1 ms of tick), past the 58.3 ms of the 60 Hz design."""
    lim = tracker_limits(scene(48.0, 0.020, 0.005), SupervisorLimits(dwell_time=0.1))
    assert lim.stale_time == pytest.approx(0.0717, abs=1e-4)
    assert lim.dwell_time == 0.1  # the other fields kept
    worst = 0.020 + 0.005 + 2 / 48 + 1e-3
    assert SupervisorLimits().stale_time < worst < lim.stale_time
    assert tracker_limits(scene(60.0, 0.02, 0.0), SupervisorLimits(), 0.0).stale_time == (
        pytest.approx(SupervisorLimits().stale_time)
    )
    # the tracker's stated jitter (5 ms), never the feed's true one (here 50 ms)
    assert tracker_limits(scene(48.0, 0.020, 0.050), SupervisorLimits()).stale_time == (
        pytest.approx(lim.stale_time)
    )
    own = SupervisorLimits(stale_time=0.2)  # a stale time of the caller's own is kept
    assert tracker_limits(scene(48.0, 0.02, 0.005), own).stale_time == 0.2


def test_the_depth_lead_is_the_pose_age_and_the_reaction():
    assert depth_lead_time(scene(48.0, 0.020, 0.005)) == pytest.approx(0.0558, abs=1e-4)
    assert depth_lead_time(scene(48.0, 0.020, 0.05)) == pytest.approx(0.0558, abs=1e-4)
    assert depth_lead_time(scene(48.0, 0.020, 0.0), 0.0) == pytest.approx(0.0508, abs=1e-4)
