"""The flange's force monitor: the tare, the axial limit, bone advancing (the rate), the lateral
limit, a stale sensor; every raise."""

import numpy as np
import pytest

from planning.errors import InputError
from robot.force_monitor import ForceLimits, ForceMonitor, ForceSource, WrenchReading

Z = np.array([0.0, 0.0, 1.0])  # the drill axis in the sensor frame
BIAS = np.array([1.5, -0.7, -3.4])  # offset + the handpiece's weight


class Scripted(ForceSource):
    """Readings at 1 kHz of ``force(t)`` [N] (the force on the bur, sensor frame) + BIAS."""

    def __init__(self, force):
        self.force = force

    @property
    def period(self):
        return 1e-3

    def read(self, t):
        return WrenchReading(t, self.force(t) + BIAS, np.zeros(3))


def run(mon, t0, t1):
    out = []
    for t in np.arange(t0, t1, 1e-3):
        out.append(mon.update(float(t), Z))
    return out


def test_the_tare_removes_the_bias_and_weight():
    mon = ForceMonitor(Scripted(lambda t: np.zeros(3)))
    run(mon, 0.0, 0.03)
    assert not mon.tare()  # fewer than tare_window readings: kept
    run(mon, 0.03, 0.06)
    assert mon.tare() and np.allclose(mon.bias, BIAS)
    run(mon, 0.06, 0.07)
    assert mon.ok and mon.cause is None and abs(mon.axial) < 1e-9


def test_drilling_thrust_passes_an_axial_push_retracts():
    """15 N of thrust ramped in over 0.1 s is within the limits; 35 N is beyond."""

    def thrust(t):
        return np.array([0.0, 0.0, -15.0 * min(1.0, max(0.0, (t - 0.1) / 0.1))])

    mon = ForceMonitor(Scripted(thrust))
    run(mon, 0.0, 0.06)
    mon.tare()
    assert all(r.ok for r in run(mon, 0.06, 0.4))
    assert mon.axial == pytest.approx(15.0)
    mon2 = ForceMonitor(Scripted(lambda t: np.array([0.0, 0.0, -35.0 if t > 0.1 else 0.0])))
    run(mon2, 0.0, 0.06)
    mon2.tare()
    res = run(mon2, 0.06, 0.11)
    assert res[-1].ok is False and mon2.cause == "axial"
    assert "axial force 35.0 N > 30.0 N" in mon2.verdict


def test_a_fast_rise_in_contact_is_bone_advancing():
    """A rise at 2000 N/s from 10 N (bone jerked onto the bur) is seen within the rate's
    window, long before the axial limit."""

    def push(t):
        return np.array([0.0, 0.0, -(10.0 + 2000.0 * max(0.0, t - 0.2))])

    mon = ForceMonitor(Scripted(push))
    run(mon, 0.0, 0.06)
    mon.tare()
    for t in np.arange(0.06, 0.25, 1e-3):
        if not mon.update(float(t), Z).ok:
            break
    assert mon.cause == "advancing" and t - 0.2 <= 0.012
    assert mon.axial < 30.0


def test_a_lateral_collision_and_a_stale_sensor():
    mon = ForceMonitor(Scripted(lambda t: np.array([13.0 if t > 0.1 else 0.0, 0.0, 0.0])))
    run(mon, 0.0, 0.06)
    mon.tare()
    run(mon, 0.06, 0.11)
    assert mon.cause == "lateral" and not mon.last.ok

    class Dead(Scripted):
        def read(self, t):
            return WrenchReading(0.0, BIAS, np.zeros(3)) if t > 0.0 else None

    dead = ForceMonitor(Dead(None))
    assert dead.update(0.0, Z).ok  # none yet, at the start
    assert not dead.update(0.02, Z).ok and dead.cause == "stale"


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"axial_limit": 0.0}, "axial_limit"),
        ({"rate_limit": float("nan")}, "rate_limit"),
        ({"window": 0}, "window"),
        ({"rate_window": 2}, "rate_window"),
    ],
)
def test_bad_limits_raise(kw, match):
    with pytest.raises(InputError, match=match):
        ForceLimits(**kw)


def test_the_rate_fit_is_least_squares_at_any_time_on_the_clock():
    """The axial force's rate (a float loop at 1 kHz) is numpy's least-squares slope, also
    hours into a session (times ~1e4 s, 1 ms apart), and 0 for coincident times."""
    from collections import deque

    from robot.force_monitor import _slope

    rng = np.random.default_rng(3)
    for t0 in (0.0, 3.6e4):
        t = t0 + 1e-3 * np.arange(12)
        f = 250.0 * (t - t0) + rng.normal(0.0, 0.5, 12)
        want = np.polyfit(t - t0, f, 1)[0]
        assert _slope(deque(zip(t.tolist(), f.tolist()))) == pytest.approx(want, rel=1e-9)
    assert _slope(deque([(1.0, 2.0)] * 5)) == 0.0
