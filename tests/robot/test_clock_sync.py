"""robot.clock_sync: the clock offset estimated online from an approach and applied once."""

from types import SimpleNamespace

import numpy as np
import pytest

from planning.errors import InputError
from robot.clock_sync import ClockSync, ClockSyncConfig
from robot.supervisor_types import State

DT = 1e-3
START, STOP = 0.3, 1.3  # the approach [s]


def _tip(t):
    """A minimum-jerk approach of 40 mm along a slanted line between START and STOP [m]."""
    s = np.clip((np.asarray(t, float) - START) / (STOP - START), 0.0, 1.0)
    f = 10 * s**3 - 15 * s**4 + 6 * s**5
    return np.array([0.1, 0.0, 0.2]) + np.outer(f, [0.03, 0.02, -0.0173])


def _state(t):
    return State.IDLE if t < START else State.APPROACH if t <= STOP else State.ALIGN


class _Tracked:
    """What ClockSync needs of a TrackedAxis: the offset it is given."""

    def __init__(self):
        self.offsets = []

    def set_clock_offset(self, offset):
        self.offsets.append(offset)


def _fused(delta, still=False, seed=3):
    rng = np.random.default_rng(seed)
    exposure = np.arange(0.0, 2.0, 1 / 48)
    p = _tip(exposure) if not still else np.tile(_tip([0.0]), (len(exposure), 1))
    p = p + np.array([2e-4, -1e-4, 3e-4]) + rng.normal(0.0, 30e-6, p.shape)  # model error
    return SimpleNamespace(
        history=[SimpleNamespace(t=t + delta, p_optical=q) for t, q in zip(exposure, p)]
    )


def _run(sync, still=False, until=2.0):
    for t in np.arange(0.0, until, DT):
        p = _tip([0.0])[0] if still else _tip([t])[0]
        sync.tick(float(t), State.IDLE if still and t > START else _state(t), p)


@pytest.mark.parametrize("delta", [0.012, -0.035, 0.0])
def test_the_offset_is_applied_once_the_stop_is_in_the_log(delta):
    tracked = _Tracked()
    sync = ClockSync(tracked, _fused(delta))
    _run(sync, until=STOP + 0.09)  # 2·max_offset after the stop not yet reached
    assert not sync.done and tracked.offsets == []
    _run(sync)
    assert sync.done and sync.applied and len(tracked.offsets) == 1
    est = sync.estimate
    assert tracked.offsets[0] == est.offset
    assert est.offset == pytest.approx(delta, abs=1e-3)
    assert abs(est.offset - delta) < 4 * est.sigma + 2e-4
    fig = sync.figures()
    assert fig["applied"] and fig["offset_ms"] == pytest.approx(est.offset * 1e3)


def test_an_offset_beyond_the_range_is_not_found_inside_it():
    sync = ClockSync(_Tracked(), _fused(0.04), ClockSyncConfig(max_offset=0.02))
    _run(sync)
    assert sync.estimate is not None and abs(sync.estimate.offset - 0.04) > 0.015


def test_a_still_arm_is_not_observable_and_nothing_is_applied():
    tracked = _Tracked()
    sync = ClockSync(tracked, _fused(0.01, still=True))
    for t in np.arange(0.0, 2.0, DT):
        sync.tick(float(t), _state(t), _tip([0.0])[0])  # the states move, the arm does not
    assert sync.done and sync.estimate is not None and not sync.estimate.observable
    assert not sync.applied and tracked.offsets == []


def test_no_fused_axis_and_too_few_frames():
    sync = ClockSync(_Tracked(), None)
    _run(sync)
    assert not sync.done and sync.figures() == {}
    empty = ClockSync(_Tracked(), SimpleNamespace(history=[]))
    _run(empty)
    assert empty.done and empty.estimate is None
    assert "frames" in empty.figures()["error"]


def test_bad_config_is_refused():
    with pytest.raises(InputError, match="max_offset"):
        ClockSyncConfig(max_offset=0.5)
    with pytest.raises(InputError, match="step"):
        ClockSyncConfig(step=0.06)
    with pytest.raises(InputError, match="min_speed"):
        ClockSyncConfig(min_speed=-1.0)
