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
