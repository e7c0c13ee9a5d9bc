"""The banner's hysteresis and the depth zone (navigation.guidance.banner)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from navigation.guidance.banner import Banner, BannerConfig, DepthZone, TrackState, Zone
from planning.errors import InputError

MM = 1e-3
DT = 1 / 48
DEG = math.radians(1.0)


def _run(banner: Banner, laterals, angle: float = 0.0, valid: bool = True) -> list[TrackState]:
    return [banner.update(k * DT, valid, lat, angle) for k, lat in enumerate(laterals)]


def _changes(states: list[TrackState]) -> int:
    return sum(a is not b for a, b in itertools.pairwise(states))


def test_no_flicker_when_hovering_at_the_threshold():
    # the raw test "lateral <= 0.5 mm" flips on most frames of this noisy hover
    rng = np.random.default_rng(1)
    lat = 0.5 * MM + rng.normal(0, 0.1 * MM, 480)
    raw = [x <= 0.5 * MM for x in lat]
    assert sum(a != b for a, b in itertools.pairwise(raw)) > 100
    states = _run(Banner(), lat)
    assert _changes(states) <= 2


def test_enters_after_dwell_and_leaves_only_past_the_exit_threshold():
    b = Banner(BannerConfig(dwell=0.1))
    states = _run(b, [2 * MM] * 10 + [0.3 * MM] * 20 + [0.7 * MM] * 20 + [0.9 * MM] * 20)
    assert states[9] is TrackState.OFF_TRACK
    assert states[10] is TrackState.OFF_TRACK  # not at once: dwell
    first_on = states.index(TrackState.ON_TRACK)
    assert 10 + 0.1 / DT - 1 <= first_on <= 10 + 0.1 / DT + 1
    assert all(s is TrackState.ON_TRACK for s in states[first_on:50])  # 0.7 mm: kept (band)
    assert states[-1] is TrackState.OFF_TRACK  # 0.9 mm > exit 0.8 mm


def test_angle_counts_too():
    b = Banner(BannerConfig(dwell=0.0))
    assert b.update(0.0, True, 0.1 * MM, 1.5 * DEG) is TrackState.ON_TRACK
    assert b.update(0.1, True, 0.1 * MM, 2.5 * DEG) is TrackState.ON_TRACK  # in the band
    assert b.update(0.2, True, 0.1 * MM, 3.5 * DEG) is TrackState.OFF_TRACK


def test_a_short_excursion_does_not_change_the_state():
    b = Banner(BannerConfig(dwell=0.15))
    states = _run(b, [0.2 * MM] * 20 + [1.5 * MM] * 3 + [0.2 * MM] * 20)
    assert states[-1] is TrackState.ON_TRACK
    assert all(s is TrackState.ON_TRACK for s in states[15:])


def test_tracking_lost_is_immediate_and_resumes_the_track_state():
    b = Banner(BannerConfig(dwell=0.05))
    _run(b, [0.2 * MM] * 20)
    assert b.state is TrackState.ON_TRACK
    assert b.update(1.0, False, None, None) is TrackState.TRACKING_LOST
    assert b.update(1.02, True, 0.2 * MM, 0.0) is TrackState.ON_TRACK


def test_initial_state_and_text():
    b = Banner()
    assert b.state is TrackState.TRACKING_LOST
    assert TrackState.ON_TRACK.text == "ON TRACK"
    assert b.update(0.0, True, 0.1 * MM, 0.0) is TrackState.OFF_TRACK  # dwell first


@pytest.mark.parametrize(
    "kw",
    [
        {"enter_lateral": 1 * MM, "exit_lateral": 0.5 * MM},
        {"enter_angle": 0.1, "exit_angle": 0.05},
        {"dwell": -1.0},
        {"near": float("nan")},
        {"near": 0.4 * MM},
    ],
)
def test_config_is_checked(kw):
    with pytest.raises(InputError):
        BannerConfig(**kw)


def test_update_rejects_non_finite_time():
    with pytest.raises(InputError):
        Banner().update(float("nan"), True, 0.0, 0.0)


def test_depth_zone_sequence_and_hysteresis():
    z = DepthZone(BannerConfig(near=3 * MM, target_zone=0.5 * MM, depth_band=0.1 * MM))
    assert z.update(None) is None
    assert z.update(10 * MM) is Zone.APPROACH
    assert z.update(2.95 * MM) is Zone.APPROACH  # within the band of the 3 mm boundary
    assert z.update(2.85 * MM) is Zone.NEAR
    assert z.update(3.05 * MM) is Zone.NEAR  # back up but within the band
    assert z.update(3.15 * MM) is Zone.APPROACH
    assert z.update(0.3 * MM) is Zone.TARGET
    assert z.update(-0.05 * MM) is Zone.TARGET
    assert z.update(-0.2 * MM) is Zone.PAST
    assert z.update(0.05 * MM) is Zone.PAST
    assert z.update(None) is Zone.PAST  # unknown: kept
    assert z.update(0.2 * MM) is Zone.TARGET


def test_depth_zone_noise_does_not_flicker():
    z = DepthZone()
    rng = np.random.default_rng(2)
    zones = [z.update(v) for v in 0.5 * MM + rng.normal(0, 0.03 * MM, 300)]
    assert sum(a is not b for a, b in itertools.pairwise(zones)) <= 1
    with pytest.raises(InputError):
        z.update(float("inf"))
