"""A sideways jaw jerk with the bur in bone, in the PyBullet closed loop (issue 14): the hole's
wall (robot.sim.drilling_load.HoleWall) drags the bur and the lateral admittance
(robot.lateral_admittance) lets it follow — without the admittance the wall is cut."""

import pytest

from robot.sim.closed_loop import ClosedLoopTrial
from robot.sim.excursion import EXCURSION_LIMIT
from robot.sim.fault_campaign import SIDEWAYS_LIMIT, run_scenario
from robot.sim.fault_inject import Scenario, draw_scenarios


@pytest.fixture(scope="module")
def jerk():
    """Scenario 5 of ``dentnav campaign --mode robot --faults jerk --trials 40 --seed 0``: the
    jaw jerks 2.53 mm in 50 ms (80 mm/s peak), 84.5° off the drill's axis (almost all
    sideways), 1.5 mm into bone."""
    return draw_scenarios(40, 0, ("jerk",))[5]


def test_the_bur_follows_the_bone_with_the_admittance_and_cuts_the_wall_without(jerk, monkeypatch):
    assert jerk.params["polar_deg"] == pytest.approx(84.5, abs=0.1)
    r = run_scenario(jerk)
    assert r["started"] and r["outcome"] == "aborted_safely"
    assert r["sideways_mm"] < SIDEWAYS_LIMIT * 1e3
    assert r["max_excursion_mm"] < EXCURSION_LIMIT * 1e3
    monkeypatch.setattr(ClosedLoopTrial, "admittance_default", None)
    off = run_scenario(jerk)
    assert off["outcome"] == "unsafe"
    assert off["max_excursion_mm"] > EXCURSION_LIMIT * 1e3
    assert off["sideways_mm"] > 2.0 * r["sideways_mm"]


#: The two unsafe jerks of ``dentnav campaign --mode robot --faults all --trials 220 --seed 0``
#: (before: both sideways in bone beyond 0.5 mm; their physics bound 0.18 and 0.01 mm).
_JERKS_220 = {
    152: Scenario(152, "jerk", 1313681727, {"shift_mm": 1.6937574236762134,
                  "duration": 0.03387514847352427, "polar_deg": 64.04704897746811,
                  "azimuth_deg": 355.93710883337417}),
    97: Scenario(97, "jerk", 1315935785, {"shift_mm": 3.721354651983293,
                 "duration": 0.07442709303966587, "polar_deg": 120.6657405315717,
                 "azimuth_deg": 16.890046676708117}),
}  # fmt: skip


@pytest.mark.parametrize("index", [152, 97])
def test_the_campaigns_last_unsafe_jerks_stay_under_the_sideways_limit(index):
    """152: 1.52 mm sideways in 34 ms (72 mm/s), away from the bur — the admittance's start
    was capped at 10 m/s² (0.55 → 0.35 mm at 20 m/s²); 97: 3.2 mm sideways while the bone
    comes 1.9 mm onto the bur — the bur's following rang at the deadband and the tracked
    jaw's motion was followed on top of the offset (0.51 → 0.18 mm with the alerted
    hysteresis and the offset consumed, robot.hold_targets).  Both now retract with the bur
    under the limit, above their physics bound."""
    r = run_scenario(_JERKS_220[index])
    assert r["started"] and r["outcome"] == "aborted_safely", r
    assert r["min_sideways_bound_mm"] < r["sideways_mm"] < 0.45
    assert r["max_excursion_mm"] < EXCURSION_LIMIT * 1e3 and r["peak_accel_ratio"] <= 1.0
