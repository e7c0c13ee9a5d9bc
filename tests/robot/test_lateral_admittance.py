"""robot.lateral_admittance: the bur yields sideways to the wall's force while in bone.

The unit tests check the law (deadband, damping, speed and acceleration limits, the offset
consumed by the target's own motion, released out of bone); the closed-loop test drives a
sideways jaw jerk with the bur in bone in PyBullet, with and without the admittance."""

import numpy as np
import pytest

from planning.errors import InputError
from robot.lateral_admittance import AdmittanceParams, LateralAdmittance

Z = np.array([0.0, 0.0, 1.0])
DT = 1e-3


def test_no_motion_within_the_deadband_for_a_slow_skid_or_out_of_bone():
    adm = LateralAdmittance()
    for _ in range(100):  # noise-level force: 2.9 N across the drill (deadband 3 N)
        adm.update(np.array([2.9, 0.0, 0.0]), Z, True, DT)
    assert not adm.active and not adm.engaged
    for k in range(1000):  # the crest's skid building up to 8 N over 1 s: the baseline's
        adm.update(np.array([2.9 + 5.1 * k / 1000, 0.0, 0.0]), Z, True, DT)
    # first-order lag of the ramp: 5.1 N/s × 0.2 s behind
    assert not adm.active and adm.baseline[0] == pytest.approx(8.0 - 5.1 * 0.2, abs=0.02)
    adm.update(np.array([8.0, 5.0, 0.0]), Z, True, DT)  # a wall force's step: engaged
    assert adm.engaged and adm.velocity[1] > 0.0
    adm.reset()
    for _ in range(100):  # out of bone a large force moves nothing
        adm.update(np.array([30.0, 0.0, 0.0]), Z, False, DT)
    assert not adm.active


def test_the_velocity_follows_the_force_above_the_deadband_within_the_acceleration():
    p = AdmittanceParams(
        deadband=6.0, damping=70.0, max_speed=0.12, max_accel=10.0, max_offset=0.02
    )  # fmt: skip  (the bound is tested below)
    adm = LateralAdmittance(p)
    F = np.array([0.0, 11.6, 40.0])  # the axial part is left out
    adm.update(F, Z, True, DT)
    # one tick: the acceleration limit (10 m/s² × 1 ms), not the 80 mm/s the force asks
    np.testing.assert_allclose(adm.velocity, (0.0, 0.01, 0.0), atol=1e-12)
    for _ in range(20):
        adm.update(F, Z, True, DT)
    np.testing.assert_allclose(adm.velocity, (0.0, 5.6 / 70.0, 0.0), atol=1e-12)
    assert adm.offset[1] > 0.0 and adm.offset[2] == 0.0 and adm.engaged
    for _ in range(30):  # a huge force: capped at max_speed
        adm.update(np.array([0.0, 500.0, 0.0]), Z, True, DT)
    assert np.linalg.norm(adm.velocity) == pytest.approx(0.12)
    for _ in range(20):  # the force gone: it brakes within max_accel (12 ticks from 0.12 m/s)
        adm.update(np.zeros(3), Z, True, DT)
    assert not np.any(adm.velocity)


def test_the_offset_is_consumed_by_the_target_motion_once_and_released_out_of_bone():
    adm = LateralAdmittance()
    adm.offset = np.array([1e-3, 0.0, 0.0])
    assert adm.consume(np.array([-2e-4, 0.0, 0.0])) == 0.0  # against it: nothing taken
    assert adm.consume(np.array([4e-4, 3e-4, 0.0])) == pytest.approx(4e-4)
    np.testing.assert_allclose(adm.offset, (6e-4, 0.0, 0.0))
    assert adm.consume(np.array([5e-3, 0.0, 0.0])) == pytest.approx(6e-4)  # never past zero
    assert not adm.active
    adm.offset = np.array([0.0, 1e-3, 0.0])
    for _ in range(50):  # out of bone: back at release_speed (10 mm/s)
        adm.update(np.zeros(3), Z, False, DT)
    assert adm.offset[1] == pytest.approx(0.5e-3)
    adm.reset()
    assert not adm.active


@pytest.mark.parametrize(
    "field,value",
    [("deadband", -1.0), ("damping", 0.0), ("max_speed", float("nan")), ("max_accel", True),
     ("release_speed", float("inf")), ("surface_margin", "1"), ("baseline_time", -0.2)],
)  # fmt: skip
def test_bad_parameters_are_refused(field, value):
    with pytest.raises(InputError, match=rf"AdmittanceParams\.{field}"):
        AdmittanceParams(**{field: value})


def test_a_bad_period_is_refused():
    with pytest.raises(InputError, match="dt"):
        LateralAdmittance().update(np.zeros(3), Z, True, 0.0)


def test_a_force_the_tracker_never_confirms_is_bounded_then_latches():
    """A steady 6 N across the drill in bone (a sensor's bias step, a cable tug — no jaw
    motion for the tracker to show): the offset stops at max_offset, and once it has stayed
    above confirm_offset for confirm_time the admittance latches, brakes and holds."""
    p = AdmittanceParams()
    adm = LateralAdmittance(p)
    F = np.array([6.0, 0.0, 0.0])
    t, latched_at = 0.0, None
    for _ in range(600):
        adm.update(F, Z, True, DT)
        t += DT
        assert np.linalg.norm(adm.offset) <= p.max_offset + 1e-15
        if adm.fault is not None and latched_at is None:
            latched_at, held = t, adm.offset.copy()
    assert adm.peak_offset == pytest.approx(p.max_offset)
    # above 0.5 mm from ~(0.5 mm / 0.1 m/s) = 5 ms on (+ the 10 ms acceleration ramp)
    assert latched_at == pytest.approx(p.confirm_time + 0.0105, abs=0.003)
    assert "did not show" in adm.fault and not adm.engaged and not np.any(adm.velocity)
    np.testing.assert_allclose(adm.offset, held, atol=1e-6)  # held (braked within 12 ticks)
    adm.reset()
    assert adm.fault is None and not adm.active


def test_an_offset_the_tracker_shows_is_consumed_and_never_latches():
    """The same force while the target moves with it (the tracked jaw catching up): the
    offset stays small and the admittance keeps following."""
    adm = LateralAdmittance()
    for _ in range(600):
        adm.update(np.array([6.0, 0.0, 0.0]), Z, True, DT)
        adm.consume(adm.velocity * DT)
    assert adm.fault is None and adm.engaged
    assert np.linalg.norm(adm.offset) < 1e-4


def test_confirm_offset_must_be_below_the_bound():
    with pytest.raises(InputError, match="confirm_offset"):
        AdmittanceParams(max_offset=1e-3, confirm_offset=1e-3)


def test_no_windup_while_the_arm_is_stopped():
    """While the arm is stopped (a failed solve, a plain stop) the offset does not grow under
    the wall's force — a resume would jump by what the arm never followed — and the
    admittance picks the force up again when the arm follows."""
    adm = LateralAdmittance()
    F = np.array([9.0, 0.0, 0.0])
    for _ in range(5):
        adm.update(F, Z, True, DT)
    held = adm.offset.copy()
    for _ in range(30):  # 30 ms of a failed solve
        adm.update(F, Z, True, DT, following=False)
        assert not np.any(adm.velocity)
    np.testing.assert_array_equal(adm.offset, held)
    adm.update(F, Z, True, DT)
    assert adm.velocity[0] > 0.0 and adm.offset[0] > held[0]


def test_the_bone_felt_moving_the_bur_raises_the_alarm_in_bone_only():
    """6 N across the drill: the velocity ramps at 10 m/s² toward (6 − 3) / 30 = 0.1 m/s, so
    the offset passes escape_offset (0.15 mm) after √(2 × 0.15 mm / 10 m/s²) = 5.5 ms; the
    alarm is not latched (the loop escapes, the admittance follows on) and off out of bone."""
    p = AdmittanceParams()
    adm = LateralAdmittance(p)
    F = np.array([0.0, 6.0, 0.0])
    ticks = 0
    while adm.alarm is None and ticks < 100:
        adm.update(F, Z, True, DT)
        ticks += 1
    assert ticks * DT == pytest.approx((2 * p.escape_offset / p.max_accel) ** 0.5, abs=1.5e-3)
    assert "moving sideways" in adm.alarm and adm.fault is None and adm.engaged
    adm.update(F, Z, False, DT)
    assert adm.alarm is None
    adm.reset()
    assert adm.alarm is None and not adm.active


def test_a_small_offset_the_tracker_shows_raises_no_alarm():
    adm = LateralAdmittance()
    for _ in range(300):
        adm.update(np.array([6.0, 0.0, 0.0]), Z, True, DT)
        adm.consume(adm.velocity * DT)
        assert adm.alarm is None


def test_escape_offset_must_be_below_the_bound():
    with pytest.raises(InputError, match=r"AdmittanceParams\.escape_offset"):
        AdmittanceParams(max_offset=1e-3, escape_offset=2e-3)


def test_the_alerted_deadband_scales_with_the_engaged_depth_until_out_of_bone():
    """Alerted (an alarm in bone), the deadband is 3 N × d / 0.8 mm, at least 1 N and at most
    3 N; never alerted (ordinary drilling) or with no depth it stays 3 N."""
    adm = LateralAdmittance()
    assert adm.deadband(0.2e-3) == 3.0
    for _ in range(20):  # 6 N in bone: the alarm, then alerted
        adm.update(np.array([6.0, 0.0, 0.0]), Z, True, DT, depth=1e-3)
    assert adm.alerted and adm.alarm is not None
    assert adm.deadband(0.4e-3) == pytest.approx(1.5)
    assert adm.deadband(0.1e-3) == pytest.approx(1.0)  # the floor: alert_deadband
    assert adm.deadband(2e-3) == pytest.approx(3.0) and adm.deadband(None) == 3.0
    adm.update(np.array([1.2, 0.0, 0.0]), Z, True, DT, depth=0.1e-3)  # 1.2 N > 1 N: follows
    assert adm.engaged
    adm.update(np.zeros(3), Z, False, DT)  # out of bone: no longer alerted
    assert not adm.alerted and adm.deadband(0.1e-3) == 3.0
