"""Colour states: the verdict for known figures, its priority, and bad thresholds."""

import math

import pytest

from navigation.display.status import DepthState, NavState, Thresholds, assess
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
