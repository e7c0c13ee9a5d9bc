"""robot.sim.fault_campaign: seeded scenarios; a camera bump and a retract after a deviation
in the closed loop, measured from truth (short, seeded trials)."""

import pytest

from planning.errors import InputError
from robot.sim.fault_campaign import (
    FAULTS,
    draw_scenarios,
    run_scenario,
    summarize_faults,
)


def test_scenarios_are_seeded_and_cycle_through_the_faults():
    a, b = draw_scenarios(12, 3), draw_scenarios(12, 3)
    assert a == b and a != draw_scenarios(12, 4)
    assert [s.fault for s in a] == list(FAULTS) * 2
    bump = next(s for s in a if s.fault == "camera_bump")
    assert 0.05 <= bump.params["angle_deg"] <= 1.0 and 0.3 <= bump.params["shift_mm"] <= 5.0
    with pytest.raises(InputError, match="faults"):
        draw_scenarios(3, 0, ("meteor",))
    with pytest.raises(InputError, match="trials"):
        draw_scenarios(0, 0)


def test_a_camera_bump_is_detected_in_one_frame_and_the_arm_holds_still():
    sc = next(s for s in draw_scenarios(6, 0, ("camera_bump",)))
    r = run_scenario(sc)
    assert r["started"] and r["detected"]
    assert r["reaction_ms"] <= 1000 / 60 + 20 + 10  # one frame period + latency + 10 ms
    assert r["outcome"] == "held" and "camera_pose" in r["causes"][0]
    assert r["sideways_mm"] < 0.5 and r["overshoot_mm"] < 0.2 and r["peak_accel_ratio"] <= 1.0


def test_a_retract_after_a_deviation_leaves_straight_and_is_deterministic():
    sc = draw_scenarios(1, 1, ("deviation",))[0]
    r = run_scenario(sc)
    assert r["outcome"] == "aborted_safely" and r["causes"][0].startswith("lateral deviation")
    assert r["sideways_mm"] < 0.2  # the estimate jumped mm sideways; the bur did not
    assert run_scenario(sc) == r  # the same seed, the same figures
    s = summarize_faults([r, {"index": 9, "fault": "dropout", "started": False}])
    assert s["unsafe_trials"] == 0 and s["per_fault"]["deviation"]["detected"] == 1
    assert s["trials"] == 1 and s["setup_refused"] == 1


def test_bone_jerked_onto_the_bur_is_felt_at_the_flange_and_retracted_from():
    """An axial jerk of the jaw (4.6 mm at 80 mm/s peak; before the force/torque sensor it
    went 1.7 mm past the plan, the tracked depth lagging): the flange's force retracts within
    a few ms and the bur stays short of the plan, straight in its hole."""
    sc = draw_scenarios(6, 0, ("axial_jerk",))[1]
    assert sc.params["shift_mm"] > 4.0
    r = run_scenario(sc)
    assert r["outcome"] == "aborted_safely" and r["causes"][0].startswith("force limit")
    assert r["reaction_ms"] <= 1000 / 60 + 20 + 10
    assert r["max_overshoot_mm"] == 0.0 and r["max_excursion_mm"] < 0.5
    assert r["peak_force_n"] > 30.0 and r["peak_accel_ratio"] <= 1.0
    s = summarize_faults([r])
    assert s["excursion_violations"] == 0 and s["depth_stop_violations"] == 0
    assert s["max_excursion_mm"] == r["max_excursion_mm"]
