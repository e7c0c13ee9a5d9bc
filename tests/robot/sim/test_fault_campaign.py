"""robot.sim.fault_campaign: seeded scenarios of every fault class in the closed loop,
measured from truth (short, seeded trials; each ends completed or aborted safely)."""

import pytest

from planning.errors import InputError
from robot.sim.fault_campaign import (
    FAULTS,
    Scenario,
    draw_scenarios,
    run_scenario,
    summarize_faults,
)
from robot.supervisor import SupervisorLimits

#: Trial seeds whose set-up reaches the plan (the start pose is drawn from the seed).
SEED_A, SEED_B = 661058652, 616130500


def _safe(r):
    """The figures every scenario must keep, whatever its fault."""
    assert r["started"] and r["outcome"] in ("completed", "aborted_safely"), r
    assert r["sideways_mm"] < 0.5 and r["max_excursion_mm"] < 0.5 and r["overshoot_mm"] < 0.2
    assert r["peak_accel_ratio"] <= 1.0 + 1e-6
    if r["reaction_ms"] is not None:
        assert (
            r["reaction_ms"]
            <= r["reaction_goal_ms"]
            == pytest.approx(1000 / 60 + 20 + 10, abs=0.01)
        )


def test_scenarios_are_seeded_and_cycle_through_the_faults():
    n = 2 * len(FAULTS)
    a, b = draw_scenarios(n, 3), draw_scenarios(n, 3)
    assert a == b and a != draw_scenarios(n, 4)
    assert [s.fault for s in a] == list(FAULTS) * 2
    assert {"latency_spike", "led_occlusion", "stray_burst", "jerk", "bur_slip"} <= set(FAULTS)
    by = {s.fault: s.params for s in a}
    bump = by["camera_bump"]
    assert 0.05 <= bump["angle_deg"] <= 1.0 and 0.3 <= bump["shift_mm"] <= 5.0
    assert 50 <= by["latency_spike"]["latency_ms"] <= 300
    assert 0.1 <= by["latency_spike"]["duration"] <= 1.0
    occ = by["led_occlusion"]
    assert occ["marker"] in ("tool", "patient") and 1 <= len(occ["leds"]) <= 2
    assert 2 <= by["stray_burst"]["strays"] <= 12
    for s in (x for x in draw_scenarios(20 * len(FAULTS), 5) if x.fault.endswith("jerk")):
        p = s.params  # ≤ 5 mm at ≤ 80 mm/s peak (the ramp's peak is 1.6× its mean)
        assert 1.0 <= p["shift_mm"] <= 5.0 and p["shift_mm"] * 1.6 / p["duration"] <= 80 + 1e-9
    assert abs(by["bur_slip"]["shift_mm"]) == pytest.approx(0.3)
    with pytest.raises(InputError, match="faults"):
        draw_scenarios(3, 0, ("meteor",))
    with pytest.raises(InputError, match="trials"):
        draw_scenarios(0, 0)


def test_a_camera_bump_holds_in_one_frame_until_the_camera_is_re_registered():
    """Detected within one frame and held; the simulated operator re-registers the camera
    from frames of the arm at rest and acknowledges; the run then resumes on the settled,
    agreeing axis and completes (before, it ended "held", outside the outcome taxonomy)."""
    sc = next(s for s in draw_scenarios(6, 0, ("camera_bump",)))
    r = run_scenario(sc)
    _safe(r)
    assert r["detected"] and "camera_pose" in r["causes"][0] and r["reregistered"]
    assert r["outcome"] == "completed" and not r["operator_abort"]
    # re-registered well within the time the supervisor gives it with the bur in bone
    assert 0.3 < r["reregister_s"] < SupervisorLimits().monitor_retract_after
    assert not any(c.startswith("monitor fault for") for c in r["causes"])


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


def test_a_dropout_ending_near_the_retract_time_never_steers_sideways_in_bone():
    """Scenario 88 of seed 0 before the new fault classes (a 0.50 s dropout): tracking came
    back just before the retract time on a restarting filter (its velocity from two frames),
    the hold resumed, the axis jumped 3 mm and the bur went 2.7 mm sideways in bone (1.6 mm
    excursion).  Now the feed stops at the first missed frame, the axis must settle first,
    and the run retracts along the drill's axis."""
    r = run_scenario(Scenario(88, "dropout", 1451889844, {"duration": 0.5027265701168601}))
    _safe(r)
    assert r["outcome"] == "aborted_safely" and r["sideways_mm"] < 0.2
    assert r["causes"][0].startswith("stale tracking") and r["reaction_ms"] <= 1000 / 60 + 21


def test_a_latency_spike_holds_on_stale_poses():
    r = run_scenario(Scenario(0, "latency_spike", SEED_A, {"latency_ms": 150.0, "duration": 0.3}))
    _safe(r)
    assert r["detected"] and any(c.startswith("stale tracking") for c in r["causes"])


def test_led_occlusion_and_a_stray_burst_stay_safe():
    r = run_scenario(
        Scenario(0, "led_occlusion", SEED_B, {"marker": "patient", "leds": [0, 2], "duration": 0.3})
    )
    _safe(r)
    assert r["outcome"] == "completed"  # two of five LEDs hidden: tracked on the other three
    r = run_scenario(Scenario(0, "stray_burst", SEED_B, {"strays": 12, "duration": 0.4}))
    _safe(r)


def test_a_jerk_off_the_bur_is_followed_and_stays_safe():
    """A 3 mm jerk of the jaw along the drill's direction into bone (the bone moves off the
    bur): seen as patient motion (the feed pauses) or a deviation, never sideways in bone."""
    p = {"shift_mm": 3.0, "duration": 3e-3 / 0.08 * 1.6, "polar_deg": 0.0, "azimuth_deg": 0.0}
    r = run_scenario(Scenario(0, "jerk", 1002314331, p))
    _safe(r)
    assert r["detected"]


def test_a_bur_slipping_out_of_the_chuck_is_felt_and_one_slipping_in_stays_short():
    """0.3 mm out of the chuck (the TRUE tip deeper than every signal says): the bone's
    contact force at the flange retracts within a few ms, straight out; 0.3 mm into the
    chuck: nothing sees it, the hole ends 0.3 mm short (the depth holds)."""
    r = run_scenario(Scenario(0, "bur_slip", 1900263484, {"shift_mm": 0.3}))
    _safe(r)
    assert r["outcome"] == "aborted_safely" and r["causes"][0].startswith("force limit")
    assert r["reaction_ms"] <= 5.0 and r["max_overshoot_mm"] == 0.0
    r = run_scenario(Scenario(0, "bur_slip", 1461204505, {"shift_mm": -0.3}))
    _safe(r)
    assert r["outcome"] == "completed" and r["max_overshoot_mm"] == 0.0


def test_a_retract_after_an_axis_mismatch_does_not_follow_the_doubted_estimate():
    """Scenario 110 of seed 0: a 0.38° / 5 mm bump, re-registered; the settled axis was
    0.43 mm off the drill's at resume, so the run retracted — but fixed to the patient's
    tracked motion, the very estimate in doubt, which took the bur 0.53 mm sideways.  The
    retract after a mismatch is frozen in base: straight out."""
    p = {"angle_deg": 0.3811200323725614, "shift_mm": 4.993816248038252}
    r = run_scenario(Scenario(110, "camera_bump", 1957684230, p))
    _safe(r)
    assert r["outcome"] == "aborted_safely" and r["reregistered"]
    assert r["causes"][1].startswith("tracked axis off the drill's axis at resume")
    assert r["sideways_mm"] < 0.2
