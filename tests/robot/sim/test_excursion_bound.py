"""robot.sim.excursion_bound: a jaw jerk's physics lower bound of the bur's excursion (known
answers), and the campaign's keys built on it (robot.sim.fault_campaign)."""

import math

import numpy as np
import pytest

from planning.errors import InputError
from robot.sim.drilling_load import HoleWall
from robot.sim.excursion_bound import ArmReach, Sensing, bound_keys, excursion_bound
from robot.sim.fault_campaign import beyond_reach, summarize_faults
from robot.sim.fault_inject import Scenario, jerk_direction

FAST = ArmReach(1e6, 1e3)  # an arm that is out / along at once
BLIND_FT = Sensing(ft_detect=1e9)  # the force never detects: the camera does


def test_the_reach_is_a_constant_acceleration_then_the_speed_limit():
    r = ArmReach(10.0, 1.0)
    assert r.distance(0.05) == pytest.approx(0.0125)
    assert r.distance(0.2) == pytest.approx(0.05 + 0.1)
    assert r.distance(-1.0) == 0.0


def test_the_reach_from_the_jacobian_sums_each_joints_share():
    J = np.array([[1.0, 0.0], [0.0, 2.0], [0.0, 0.0]])
    r = ArmReach.from_jacobian(J, [3.0, 4.0], [1.0, 1.0], [0.0, 5.0, 0.0])
    assert (r.accel, r.speed) == (pytest.approx(8.0), pytest.approx(2.0))
    d = ArmReach.from_jacobian(J, [3.0, 4.0], [1.0, 1.0], [1.0, 1.0, 0.0])
    assert d.accel == pytest.approx((3.0 + 8.0) / math.sqrt(2.0))
    with pytest.raises(InputError, match="u"):
        ArmReach.from_jacobian(J, [3.0, 4.0], [1.0, 1.0], [0.0, 0.0, 0.0])


def test_camera_detection_then_an_instant_lift_leaves_the_ramp_at_that_time():
    """1 mm sideways over 0.1 s, seen by the camera at 0.5 mm (t = 50 ms) + 20 ms latency:
    the jaw has moved (1 − cos 0.7π)/2 mm by then, and the bur is out at once."""
    s = Sensing(ft_detect=1e9, camera_detect=0.5e-3, camera_latency=0.02)
    b = excursion_bound(1e-3, 0.0, 0.1, 1e-5, FAST, ArmReach(1e-9, 1e-9), s, radius=0.5e-3)
    assert b.detected_by == "camera" and b.detect_time == pytest.approx(0.07, abs=2e-5)
    moved = 1e-3 * (1.0 - math.cos(0.7 * math.pi)) / 2.0
    assert b.exit_time == pytest.approx(0.07, abs=5e-5)
    assert b.lift_gap == pytest.approx(moved, rel=1e-3) and b.gap == pytest.approx(moved, rel=1e-3)
    assert b.excursion == pytest.approx(moved - 0.5e-3, rel=1e-2)


def test_the_wall_force_detects_once_past_the_clearance_and_its_elastic_reach():
    """5 mm sideways over 0.1 s at 1.5 mm engaged: k = 5.6e7 N/m² × 1.5 mm in series with
    the bur's 1.4e5 N/m; 2 N once 0.02 mm + 2 N / k_eff moved, + 1 ms latency + 1 ms sample."""
    wall = HoleWall()
    k = wall.stiffness * 1.5e-3
    k_eff = k / (1.0 + k / wall.bur_stiffness)
    need = (wall.clearance + 2.0 / k_eff) / 5e-3
    t = 0.1 / math.pi * math.acos(1.0 - 2.0 * need)
    b = excursion_bound(5e-3, 0.0, 0.1, 1.5e-3, FAST, FAST)
    assert b.detected_by == "force" and b.detect_time == pytest.approx(t + 2e-3, abs=2e-5)
    assert b.gap < 1e-4 and b.excursion == 0.0  # the best reaction keeps up


def test_a_shallow_bur_is_not_felt_and_a_bur_never_lifted_sees_the_whole_jerk():
    """At 0.2 mm engaged the wall's side-cutting force caps at 7.8 N/mm × 0.2 mm = 1.6 N,
    under the 2 N threshold: only the camera sees the jerk.  An arm that cannot move: the whole
    3 mm sideways in bone, less the drill's 1 mm radius."""
    slow = ArmReach(1e-9, 1e-9)
    b = excursion_bound(3e-3, 0.0, 0.06, 0.2e-3, slow, slow)
    assert b.detected_by == "camera" and b.exit_time == math.inf
    assert b.gap == pytest.approx(3e-3) and b.excursion == pytest.approx(2e-3)
    assert b.lift_excursion == pytest.approx(2e-3)


def test_bone_onto_the_bur_deepens_the_engagement_and_the_contact_force_detects():
    b_in = excursion_bound(3e-3, 3e-3, 0.1, 1.5e-3, ArmReach(5.0, 0.1), ArmReach(5.0, 0.1))
    b_out = excursion_bound(3e-3, -3e-3, 0.1, 1.5e-3, ArmReach(5.0, 0.1), ArmReach(5.0, 0.1))
    assert b_in.exit_time > b_out.exit_time and b_in.lift_gap > b_out.lift_gap
    assert b_in.detect_time < b_out.detect_time


@pytest.mark.parametrize(
    ("kw", "field"),
    [({"lateral": -1e-3}, "lateral"), ({"duration": 0.0}, "duration"),
     ({"onto": math.nan}, "onto"), ({"depth0": -1.0}, "depth0")],
)  # fmt: skip
def test_bad_inputs_name_their_field(kw, field):
    args = {"lateral": 1e-3, "onto": 0.0, "duration": 0.05, "depth0": 1e-3, "lift": FAST,
            "follow": FAST} | kw  # fmt: skip
    with pytest.raises(InputError, match=field):
        excursion_bound(**args)


def test_bad_limits_name_their_field():
    with pytest.raises(InputError, match=r"ArmReach\.accel"):
        ArmReach(0.0, 1.0)
    with pytest.raises(InputError, match=r"Sensing\.ft_detect"):
        Sensing(ft_detect=-1.0)
    with pytest.raises(InputError, match=r"Sensing\.camera_latency"):
        Sensing(camera_latency=math.inf)


def test_the_campaign_counts_unsafe_trials_beyond_reach_beside_the_unsafe_ones():
    assert jerk_direction(Scenario(0, "solver", 1, {"ticks": 3.0})) is None
    d = jerk_direction(Scenario(0, "jerk", 1, {"polar_deg": 180.0, "azimuth_deg": 0.0}))
    assert d == pytest.approx([0.0, 0.0, -1.0])  # onto the drill
    base = {"started": True, "fault": {"type": "jerk"}, "reaction_ms": 5.0, "detected": True,
            "sideways_mm": 0.9, "overshoot_mm": 0.0, "max_excursion_mm": 0.1,
            "peak_accel_ratio": 1.0, "reaction_goal_ms": 46.7}  # fmt: skip
    keys = bound_keys(None)
    assert keys["min_excursion_bound_mm"] == 0.0 and keys["bound_detected_by"] is None
    far = base | {"outcome": "unsafe", "min_excursion_bound_mm": 0.0, "min_sideways_bound_mm": 0.7}
    near = base | {"outcome": "unsafe"} | keys
    safe = base | {"outcome": "aborted_safely", "min_sideways_bound_mm": 0.9}
    assert [beyond_reach(r) for r in (far, near, safe)] == [True, False, False]
    s = summarize_faults([far, near, safe])
    assert s["unsafe_trials"] == 2 and s["unsafe_beyond_reach"] == 1
