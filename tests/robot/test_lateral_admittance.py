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
        deadband=6.0,
        damping=70.0,
        max_speed=0.12,
        max_accel=10.0,
        max_offset=0.02,
        observer=False,
    )  # fmt: skip  (the plain law; the bound is tested below)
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
    t, latched_at, above_at = 0.0, None, None
    for _ in range(600):
        adm.update(F, Z, True, DT)
        t += DT
        assert np.linalg.norm(adm.offset) <= p.max_offset + 1e-15
        if above_at is None and np.linalg.norm(adm.offset) > p.confirm_offset:
            above_at = t
        if adm.fault is not None and latched_at is None:
            latched_at, held = t, adm.offset.copy()
    assert adm.peak_offset == pytest.approx(p.max_offset)
    # latched confirm_time after the offset first passed confirm_offset (one tick's rounding)
    assert latched_at == pytest.approx(above_at + p.confirm_time, abs=1.5e-3)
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


def test_no_windup_while_the_arm_is_stopped():
    """While the arm is stopped (a failed solve, a plain stop) the offset does not grow under
    the wall's force — a resume would jump by what the arm never followed — and the
    admittance picks the force up again when the arm follows."""
    adm = LateralAdmittance()
    F = np.array([9.0, 0.0, 0.0])
    for _ in range(5):
        adm.update(F, Z, True, DT)
    held, v0 = adm.offset.copy(), float(adm.velocity[0])
    assert v0 > 0.0
    step = adm.params.max_accel * DT
    for i in range(30):  # 30 ms of a failed solve: v brakes as the stopping arm does
        adm.update(F, Z, True, DT, following=False)
        assert float(adm.velocity[0]) == pytest.approx(max(v0 - (i + 1) * step, 0.0), abs=1e-12)
    assert not np.any(adm.velocity)
    np.testing.assert_array_equal(adm.offset, held)
    adm.update(F, Z, True, DT)
    assert adm.velocity[0] > 0.0 and adm.offset[0] > held[0]


def test_one_tick_of_a_failed_solve_does_not_throw_the_following_speed_away():
    """A solver fault mid-jerk (one plain-stop tick): before, the admittance's velocity was
    zeroed and re-ramped from rest while the jaw ran on at 70 mm/s (the fault campaign's
    jerk 152 of 220 at 15 m/s²: 0.64 mm sideways); now it loses one tick's braking."""
    adm = LateralAdmittance()
    for _ in range(10):
        adm.update(np.array([12.0, 0.0, 0.0]), Z, True, DT)
    v0 = float(np.linalg.norm(adm.velocity))
    assert v0 > 0.05
    adm.update(np.array([12.0, 0.0, 0.0]), Z, True, DT, following=False)
    assert float(np.linalg.norm(adm.velocity)) == pytest.approx(
        v0 - adm.params.max_accel * DT, abs=1e-12
    )


def test_alerted_the_observer_follows_on_below_the_deadband_down_to_the_release_force():
    """Following a jerk the force settles at the deadband, so an overshoot of the bur dipped
    it below and the observer restarted from rest with the jaw still moving (a relaxation
    cycle: the fault campaign's jerk 97 of 220 rang 10 ↔ 120 mm/s).  Alerted (the bone felt
    moving), once engaged it stays so down to ``release_force`` (1 N); ordinary drilling,
    never alerted, keeps the 3 N deadband both ways."""
    adm = LateralAdmittance()
    adm.update(np.array([2.0, 0.0, 0.0]), Z, True, DT)
    assert not adm.engaged  # 2 N < 3 N
    for _ in range(30):  # 8 N: the bur follows, past escape_offset: alerted
        adm.update(np.array([8.0, 0.0, 0.0]), Z, True, DT)
    assert adm.alerted and adm.engaged and adm.velocity[0] > 0.0
    adm.update(np.array([2.0, 0.0, 0.0]), Z, True, DT)
    assert adm.engaged and adm.velocity[0] > 0.0  # 2 N: below the deadband, above 1 N
    adm.update(np.array([0.8, 0.0, 0.0]), Z, True, DT)
    assert not adm.engaged  # below the release force: the observer starts afresh
    quiet = LateralAdmittance()  # not alerted: engaged above 3 N, released below it
    for _ in range(3):
        quiet.update(np.array([4.0, 0.0, 0.0]), Z, True, DT)
    assert quiet.engaged and not quiet.alerted
    quiet.update(np.array([2.0, 0.0, 0.0]), Z, True, DT)
    assert not quiet.engaged


def test_the_bone_felt_moving_the_bur_raises_the_alarm_in_bone_only():
    """6 N across the drill: the velocity ramps at 20 m/s² toward (6 − 3) / 30 = 0.1 m/s, so
    the offset passes escape_offset (0.15 mm) after √(2 × 0.15 mm / 20 m/s²) = 3.9 ms; the
    alarm is not latched (the loop escapes, the admittance follows on) and off out of bone."""
    p = AdmittanceParams(observer=False)  # the plain law's known ramp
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


def _wall_loop(
    params: AdmittanceParams,
    delay_ticks: int = 3,
    k: float = 52.5e3,
    v_jaw: float = 0.05,
    t_move: float = 0.04,
    ticks: int = 300,
) -> np.ndarray:
    """The 1-D loop: a wall (the jaw) of stiffness ``k`` [N/m] with a 20 µm clearance moves
    at ``v_jaw`` [m/s] for ``t_move`` [s] then stops; the force reaches the admittance half
    the ``delay_ticks`` late (the sensor) and the bur follows the offset the other half late
    (the servo).  Rows: jaw [m], bur [m], true force [N], admittance velocity [m/s]."""
    adm = LateralAdmittance(params)
    forces, offsets = [0.0] * (delay_ticks + 1), [0.0] * (delay_ticks + 1)
    sense = delay_ticks // 2
    x_bur, rows = 0.0, []
    for i in range(ticks):
        x_jaw = v_jaw * min(i * DT, t_move)
        gap = x_jaw - x_bur
        f = k * (abs(gap) - 2e-5) * np.sign(gap) if abs(gap) > 2e-5 else 0.0
        forces.append(f)
        adm.update(np.array([forces[-1 - sense], 0.0, 0.0]), Z, True, DT, depth=1.5e-3)
        offsets.append(float(adm.offset[0]))
        x_bur = offsets[-1 - (delay_ticks - sense)]
        rows.append((x_jaw, x_bur, f, float(adm.velocity[0])))
    return np.array(rows)


def test_a_moving_wall_with_a_delayed_force_the_old_law_oscillates_the_observer_settles():
    """3 ms of loop delay (the stated ``loop_delay``) against 52.5 kN/m (the wall at 1.5 mm
    engaged in series with the bur): the plain law's (k/b)·τ = 1750 s⁻¹ × 3 ms = 5.25 > π/2 —
    it rings between the two walls with the force beyond ±25 N; the observer's loop follows
    the wall within 0.35 mm and, the wall stopped, rests at the deadband (3 N) without
    ringing."""
    old = _wall_loop(AdmittanceParams(observer=False, max_offset=0.02, confirm_time=1.0))
    new = _wall_loop(AdmittanceParams(max_offset=0.02, confirm_time=1.0))
    tail_old, tail_new = old[150:], new[150:]
    # ringing (±29 N at the 20 m/s² acceleration bound; ±40 N at the former 10 m/s²)
    assert tail_old[:, 2].max() > 25.0 and tail_old[:, 2].min() < -25.0
    assert np.ptp(tail_new[:, 2]) < 0.5 and abs(tail_new[-1, 2]) <= 3.0 + 0.05
    assert np.abs(new[:, 0] - new[:, 1]).max() < 0.35e-3
    assert np.abs(tail_new[:, 3]).max() < 1e-6  # at rest (a creep of < 1 µm/s)
    flips = np.count_nonzero(np.diff(np.sign(np.round(new[80:, 3], 6))) != 0)
    assert flips <= 1  # the velocity crosses zero at most once (its brake)


def test_the_observer_follows_a_steady_wall_at_its_speed_with_the_force_at_the_deadband():
    """The wall moving on at 50 mm/s (the delay as stated): the bur's velocity converges to
    50 mm/s and the force to the deadband (the feed-forward carries the speed; the correction
    only the residue) — the plain law would need 3 + 0.05 × 30 = 4.5 N and rings instead."""
    p = AdmittanceParams(max_offset=0.02, confirm_time=1.0)  # the loop has no tracker
    rows = _wall_loop(p, v_jaw=0.05, t_move=1.0, ticks=250)
    assert rows[-1, 3] == pytest.approx(0.05, rel=0.02)
    assert rows[-1, 2] == pytest.approx(p.deadband, abs=0.3)
