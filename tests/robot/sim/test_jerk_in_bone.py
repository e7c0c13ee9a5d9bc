"""A sideways jaw jerk with the bur in bone, in the PyBullet closed loop (issue 14): the hole's
wall (robot.sim.drilling_load.HoleWall) drags the bur and the lateral admittance
(robot.lateral_admittance) lets it follow — without the admittance the wall is cut."""

import pytest

from robot.sim.closed_loop import ClosedLoopTrial
from robot.sim.excursion import EXCURSION_LIMIT
from robot.sim.fault_campaign import SIDEWAYS_LIMIT, run_scenario
from robot.sim.fault_inject import draw_scenarios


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
