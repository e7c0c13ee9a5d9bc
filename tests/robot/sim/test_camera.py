"""robot.sim.camera: the camera feed's rate, latency and latency jitter."""

import numpy as np
import pytest

from planning.errors import InputError
from robot.sim.camera import SimulatedPoseFeed
from robot.tracked_axis import TrackedFrame


def _feed(**kw) -> SimulatedPoseFeed:
    feed = SimulatedPoseFeed(None, None, {}, np.eye(4), {}, fps=48.0, latency=0.02, **kw)
    feed.capture = lambda t, q: TrackedFrame(t, {}, q)  # no rendering: timing only
    return feed


def test_frames_arrive_at_48_hz_after_a_jittered_latency_in_order():
    feed = _feed(latency_jitter=0.005, seed=1)
    got = []
    for k in range(2000):
        t = k * 1e-3
        got += [(t, fr.timestamp) for fr in feed.poll(t, np.zeros(7))]
    delays = np.array([a - e for a, e in got])
    exposures = np.array([e for _, e in got])
    assert 94 <= len(got) <= 96  # 48 Hz over 2 s, less the last latency
    assert delays.min() >= 0.015 - 1e-9 and delays.max() <= 0.025 + 1e-3
    assert delays.std() > 1e-3  # jittered
    assert np.all(np.diff(exposures) > 0)
    steady = _feed()
    d = [k * 1e-3 - fr.timestamp for k in range(200) for fr in steady.poll(k * 1e-3, np.zeros(7))]
    np.testing.assert_allclose(d, 0.02, atol=1e-9)


def test_a_jitter_beyond_the_latency_is_refused():
    with pytest.raises(InputError, match="latency_jitter"):
        _feed(latency_jitter=0.03)


@pytest.mark.parametrize("offset", [0.004, -0.003])
def test_a_clock_offset_stamps_frames_on_the_camera_clock_with_the_joints_at_the_stamp(offset):
    feed = _feed(clock_offset=offset)
    feed.capture = lambda t, q: TrackedFrame(t + feed.clock_offset, {}, q)
    got = []
    for k in range(300):
        t = k * 1e-3
        q = np.full(7, t)  # a joint ramp: q tells the time it was logged at
        got += [(t, fr) for fr in feed.poll(t, q)]
    assert len(got) >= 10
    for t_arrive, fr in got:
        exposure = fr.timestamp - offset
        assert t_arrive - exposure == pytest.approx(0.02, abs=1e-9)
        # the joints logged at the stamp (before the log starts: its first entry)
        np.testing.assert_allclose(fr.q, max(fr.timestamp, 0.0), atol=1e-9)


def test_a_clock_offset_beyond_100_ms_is_refused():
    with pytest.raises(InputError, match="clock_offset"):
        _feed(clock_offset=0.2)
