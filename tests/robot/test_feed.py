"""Ruckig feed profiles and the online task-space approach."""

import math

import numpy as np
import pytest

from planning import se3
from planning.errors import InputError
from planning.trajectory import FeedLimits
from robot.feed import LinearFeed, RuckigFeed, TaskSpaceApproach


def test_ruckig_feed_respects_its_limits_and_ends_at_rest():
    lim = FeedLimits(feed_rate=2e-3, feed_acceleration=20e-3, feed_jerk=200e-3)
    feed = RuckigFeed(lim)
    feed.start(1.0, -0.005, 0.0103)
    ts = np.arange(1.0, 1.0 + feed.duration + 0.5, 1e-3)
    d = np.array([feed.sample(t)[0] for t in ts])
    v = np.array([feed.sample(t)[1] for t in ts])
    assert d[0] == pytest.approx(-0.005) and d[-1] == pytest.approx(0.0103)
    assert np.max(v) <= 2e-3 + 1e-9
    assert np.max(np.abs(np.diff(v) / 1e-3)) <= 20e-3 * 1.01
    assert np.all(np.diff(d) >= -1e-12)  # never backs up
    assert feed.sample(ts[-1])[2] and not feed.sample(1.1)[2]
    # the velocity is the derivative of the depth
    assert np.allclose(np.gradient(d, 1e-3)[5:-5], v[5:-5], atol=2e-6)


def test_retract_profile_and_initial_rate():
    feed = RuckigFeed(FeedLimits(), "retract")
    feed.start(0.0, 0.010, -0.005, rate_from=0.0)
    assert feed.speed == pytest.approx(FeedLimits().retract_rate)
    assert feed.sample(100.0) == (-0.005, 0.0, True)
    with pytest.raises(InputError, match="kind"):
        RuckigFeed(kind="plunge")


def test_linear_feed():
    feed = LinearFeed(0.002)
    feed.start(1.0, -0.001, 0.003)
    assert feed.sample(1.5) == pytest.approx((0.0, 0.002, False))
    assert feed.sample(4.0) == (0.003, 0.0, True)
    with pytest.raises(InputError, match="feed speed"):
        LinearFeed(0.0)


def test_approach_converges_on_a_moving_axis():
    """The virtual frame starts at the tip's pose and ends on the pre-entry pose of an axis
    that keeps moving (re-targeted every tick), with the axis's velocity."""
    standoff, dt = 0.005, 1e-3
    app = TaskSpaceApproach(standoff, dt)
    T_path0 = se3.frame_from_z((0.0, 0.1, -1.0), (0.55, 0.0, 0.30))
    v = np.array([1e-3, -0.5e-3, 0.0])
    T_tip = se3.from_rotvec((0.15, 0.0, 0.0)) @ se3.frame_from_z((0.0, 0.0, -1.0))
    T_tip[:3, 3] = (0.58, 0.02, 0.33)
    app.start(T_tip, np.zeros(3), T_path0)
    T_v, _, _, _ = app.step(T_path0, v, np.zeros(3))
    p_ref = T_v[:3, 3] - standoff * T_v[:3, 2]
    assert np.linalg.norm(p_ref - T_tip[:3, 3]) < 1e-4  # starts where the tip is
    assert se3.angle_between(T_v[:3, 2], T_tip[:3, 2]) < 1e-3
    for k in range(1, 4000):
        T_path = T_path0.copy()
        T_path[:3, 3] += v * k * dt
        T_v, v_v, _, _ = app.step(T_path, v, np.zeros(3))
        speed = np.linalg.norm(v_v)
        assert speed < 0.1
    assert np.linalg.norm(T_v[:3, 3] - T_path[:3, 3]) < 1e-5
    assert se3.angle_between(T_v[:3, 2], T_path[:3, 2]) < math.radians(0.01)
    assert np.allclose(v_v, v, atol=1e-5)


def test_approach_needs_a_start():
    with pytest.raises(InputError, match="approach"):
        TaskSpaceApproach(0.005).step(np.eye(4))
    with pytest.raises(InputError, match="standoff"):
        TaskSpaceApproach(0.0)
