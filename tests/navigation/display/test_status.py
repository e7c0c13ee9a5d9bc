"""Colour states: the verdict for known figures, its priority, and bad thresholds."""

import itertools
import math

import pytest

from navigation.display.status import (
    DepthState,
    Hysteresis,
    NavState,
    StatusFilter,
    Thresholds,
    assess,
)
from navigation.guidance.guide import figures
from planning import se3
from planning.errors import InputError

MM = 1e-3
D = 10 * MM


def figs(lateral=0.0, depth=5 * MM, angle_deg=0.0):
    axis = [math.sin(math.radians(angle_deg)), 0.0, math.cos(math.radians(angle_deg))]
    return figures(se3.frame_from_z(axis, [lateral, 0.0, depth]), D)


@pytest.mark.parametrize(
    ("kw", "expected"),
    [
        ({"lateral": 0.3 * MM, "angle_deg": 1.0}, NavState.ON_TRACK),
        ({"lateral": 0.5 * MM, "angle_deg": 2.0}, NavState.ON_TRACK),  # limits are inclusive
        ({"lateral": 0.51 * MM}, NavState.OFF_TRACK),
        ({"angle_deg": 2.2}, NavState.OFF_TRACK),
        ({"depth": D - 0.6 * MM}, NavState.NEAR_DEPTH),
        ({"depth": D - 1.0 * MM}, NavState.NEAR_DEPTH),
        ({"depth": D - 1.2 * MM}, NavState.ON_TRACK),
        ({"depth": D + 0.4 * MM}, NavState.PAST_DEPTH),
        # depth outranks the lateral verdict
        ({"depth": D + 0.4 * MM, "lateral": 2 * MM}, NavState.PAST_DEPTH),
        ({"depth": D - 0.5 * MM, "lateral": 2 * MM}, NavState.NEAR_DEPTH),
    ],
)
def test_states_for_known_figures(kw, expected):
    v = assess(figs(**kw), None)
    assert v.state is expected
    assert v.reason is None
    assert v.banner == expected.value.replace("_", " ").upper()


def test_per_figure_verdicts():
    v = assess(figs(lateral=0.8 * MM, angle_deg=1.0, depth=D + 0.1 * MM), None)
    assert (v.lateral_ok, v.angle_ok, v.depth) == (False, True, DepthState.PAST)


def test_tracking_lost_outranks_everything():
    v = assess(figs(depth=D + 1 * MM), "stale poses")
    assert v.state is NavState.TRACKING_LOST
    assert v.banner == "TRACKING LOST — stale poses"
    assert v.depth is DepthState.PAST  # the numbers still know what the last pose said
    none = assess(None, None)
    assert none.state is NavState.TRACKING_LOST and none.lateral_ok is None


def test_configurable_thresholds():
    th = Thresholds(lateral=1.0 * MM, angle=math.radians(3), near_depth=2 * MM, past_depth=0.5 * MM)
    assert assess(figs(lateral=0.8 * MM, angle_deg=2.5), None, th).state is NavState.ON_TRACK
    assert assess(figs(depth=D - 1.5 * MM), None, th).state is NavState.NEAR_DEPTH
    assert assess(figs(depth=D + 0.3 * MM), None, th).state is NavState.NEAR_DEPTH
    assert assess(figs(depth=D + 0.6 * MM), None, th).state is NavState.PAST_DEPTH


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"lateral": 0.0}, "thresholds.lateral"),
        ({"lateral": float("nan")}, "thresholds.lateral"),
        ({"angle": 2.0}, "thresholds.angle"),  # degrees given as radians
        ({"near_depth": -1e-3}, "thresholds.near_depth"),
        ({"past_depth": 1.0}, "thresholds.past_depth"),
    ],
)
def test_bad_thresholds(kw, field):
    with pytest.raises(InputError, match=field):
        Thresholds(**kw)


def test_assess_rejects_non_figures():
    with pytest.raises(InputError, match="figures"):
        assess((0.1, 0.2), None)


# --- hysteresis over a sequence (StatusFilter) ---------------------------------------------


def run(filt, seq, dt=1 / 48):
    return [filt.update(f, lost, i * dt).state for i, (f, lost) in enumerate(seq)]


def test_no_flicker_at_the_lateral_limit():
    """Noise about the 0.5 mm limit flips the raw verdict every frame; the filter holds."""
    filt = StatusFilter()
    lats = [0.45, 0.55, 0.48, 0.6, 0.52, 0.47, 0.58, 0.5] * 4
    raw = [assess(figs(lateral=v * MM), None).state for v in lats]
    held = run(filt, [(figs(lateral=v * MM), None) for v in lats])
    flips = lambda s: sum(a is not b for a, b in itertools.pairwise(s))  # noqa: E731
    assert flips(raw) >= 10
    assert flips(held) == 0 and held[0] is NavState.ON_TRACK


def test_leaving_on_track_needs_the_band_and_the_dwell():
    filt = StatusFilter()  # band 0.3 mm above 0.5 mm, dwell 0.15 s
    seq = [(figs(lateral=0.2 * MM), None)] + [(figs(lateral=0.9 * MM), None)] * 12
    states = run(filt, seq, dt=0.02)
    first_off = states.index(NavState.OFF_TRACK)
    assert 0.15 <= (first_off - 1) * 0.02 <= 0.15 + 0.02 + 1e-9  # after the dwell, not before
    # 0.7 mm is inside the band: once ON TRACK, it stays
    filt = StatusFilter()
    states = run(filt, [(figs(lateral=0.2 * MM), None)] + [(figs(lateral=0.7 * MM), None)] * 30)
    assert set(states) == {NavState.ON_TRACK}


def test_tracking_lost_at_once_and_the_track_state_resumes():
    filt = StatusFilter()
    seq = [(figs(lateral=0.2 * MM), None)] * 3 + [(None, "stale poses")]
    seq += [(figs(lateral=0.7 * MM), None)]  # inside the band: still ON TRACK
    states = run(filt, seq)
    assert states[3] is NavState.TRACKING_LOST
    assert states[4] is NavState.ON_TRACK


def test_depth_band_holds_near_depth_until_clearly_back():
    filt = StatusFilter()
    seq = [(figs(depth=D - 0.95 * MM), None), (figs(depth=D - 1.05 * MM), None)]
    assert run(filt, seq) == [NavState.NEAR_DEPTH, NavState.NEAR_DEPTH]
    assert assess(figs(depth=D - 1.05 * MM), None).state is NavState.ON_TRACK


def test_a_jump_in_time_starts_afresh():
    filt = StatusFilter()
    filt.update(figs(lateral=0.2 * MM), None, 0.0)
    assert filt.update(figs(lateral=0.7 * MM), None, 0.02).state is NavState.ON_TRACK
    # a snapshot 5 s later (or earlier) is assessed on its own
    assert filt.update(figs(lateral=0.7 * MM), None, 5.0).state is NavState.OFF_TRACK
    filt.update(figs(lateral=0.2 * MM), None, 5.02)
    assert filt.update(figs(lateral=0.7 * MM), None, 1.0).state is NavState.OFF_TRACK


def test_hysteresis_rejects_bad_values():
    with pytest.raises(InputError, match=r"hysteresis\.dwell"):
        Hysteresis(dwell=-1.0)
    with pytest.raises(InputError, match=r"hysteresis\.max_gap"):
        Hysteresis(max_gap=math.nan)
    with pytest.raises(InputError, match="finite time"):
        StatusFilter().update(figs(), None, math.inf)
