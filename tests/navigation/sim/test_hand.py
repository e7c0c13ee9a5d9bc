"""The simulated hand: tremor and drift statistics, reaction delay, drilling to depth on a
perfect display, holding when tracking is lost, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import welch

from navigation.guidance.guide import Guidance, GuidanceStatus, figures
from navigation.sim.hand import HandConfig, Phase, SimulatedHand, exp_so3, log_so3
from planning import se3
from planning.errors import InputError

MM = 1e-3
D = 10.5 * MM
FPS, SUB = 48.0, 5
DT = 1.0 / (FPS * SUB)
T_CAM_PATH = se3.frame_from_z(
    (0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)), (0.05, 0.03, 0.55)
)
QUIET = {"tremor_rms": 0.0, "angular_tremor_rms": 0.0, "drift_rms": 0.0, "angular_drift_rms": 0.0}


def _start() -> np.ndarray:
    """25 mm back along the axis, 4 mm aside, tilted 10°."""
    T = T_CAM_PATH @ se3.make_transform(None, (0.004, 0.0, -0.025))
    return T @ se3.from_rotvec((math.radians(10.0), 0.0, 0.0))


def _drive(hand: SimulatedHand, t_end: float, lost=lambda t: False):
    """Show the hand a perfect display (the truth) every frame; return (t, T_path_tip)."""
    out = []
    for k in range(int(t_end * FPS)):
        t = k / FPS
        T_path_tip = se3.invert(T_CAM_PATH) @ hand.T_cam_tip(t)
        if lost(t):
            g = Guidance(GuidanceStatus.MISSING_TOOL, None, None, None)
        else:
            g = Guidance(GuidanceStatus.OK, figures(T_path_tip, D), T_path_tip, 0.02)
        hand.see(t, t + 0.02, g, T_CAM_PATH)
        out.append((t, T_path_tip))
        for _ in range(SUB):
            hand.step()
        if hand.done:
            break
    return out


def test_rotation_helpers_are_inverse():
    rng = np.random.default_rng(0)
    for _ in range(50):
        v = rng.normal(size=3)
        v *= rng.uniform(0, 3.1) / np.linalg.norm(v)  # angles below π
        np.testing.assert_allclose(log_so3(exp_so3(v)), v, atol=1e-9)
    np.testing.assert_allclose(exp_so3(np.zeros(3)), np.eye(3))


def test_tremor_is_band_limited_with_its_rms():
    cfg = HandConfig(rest_time=100.0, drift_rms=0.0, angular_drift_rms=0.0, tremor_rms=0.15 * MM)
    hand = SimulatedHand(_start(), D, cfg, np.random.default_rng(1), DT, duration=10.0)
    ts = np.arange(0, 10.0, DT)
    p0 = hand.p.copy()
    x = np.array([hand.T_cam_tip(t)[:3, 3] - p0 for t in ts])
    rms = math.sqrt(float(np.mean(np.sum(x**2, axis=1))))
    assert rms == pytest.approx(0.15 * MM, rel=0.05)
    f, pxx = welch(x[:, 0], fs=1.0 / DT, nperseg=1024)
    assert 8.0 <= f[np.argmax(pxx)] <= 12.0
    band = (f >= 7.0) & (f <= 13.0)
    assert pxx[band].sum() / pxx.sum() > 0.8
    ang = [se3.rotation_distance(hand.T_cam_tip(t), hand.T_cam_tip(0.0)) for t in ts[::10]]
    assert 0.03 < math.degrees(np.sqrt(np.mean(np.square(ang)))) < 0.6  # angular tremor


def test_drift_is_slow_and_of_its_size():
    cfg = HandConfig(rest_time=1e3, tremor_rms=0.0, angular_tremor_rms=0.0, drift_rms=0.3 * MM)
    hand = SimulatedHand(_start(), D, cfg, np.random.default_rng(2), DT, duration=120.0)
    ts = np.arange(0, 120.0, DT)
    x = np.array([hand.T_cam_tip(t)[:3, 3] - hand.p for t in ts])
    rms = math.sqrt(float(np.mean(np.sum(x**2, axis=1))))
    assert 0.15 * MM < rms < 0.45 * MM
    f, pxx = welch(x[:, 1], fs=1.0 / DT, nperseg=8192)
    assert pxx[f < 1.0].sum() / pxx.sum() > 0.9  # seconds-scale wander


def test_the_hand_waits_its_reaction_delay():
    cfg = HandConfig(rest_time=0.0, reaction_delay=0.2, **QUIET)
    hand = SimulatedHand(_start(), D, cfg, np.random.default_rng(3), DT, duration=5.0)
    p0 = hand.p.copy()
    path = []
    for k in range(int(0.6 * FPS)):
        t = k / FPS
        T_path_tip = se3.invert(T_CAM_PATH) @ hand.T_cam_tip(t)
        g = Guidance(GuidanceStatus.OK, figures(T_path_tip, D), T_path_tip, 0.02)
        hand.see(t, t + 0.02, g, T_CAM_PATH)
        for _ in range(SUB):
            hand.step()
            path.append((hand.t, np.linalg.norm(hand.p - p0)))
    before = [d for t, d in path if t <= 0.22 - 1e-9]
    after = [d for t, d in path if t >= 0.5]
    assert max(before) == 0.0  # nothing seen has acted yet (latency 20 ms + 200 ms)
    assert min(after) > 0.5 * MM


@pytest.mark.parametrize(("quiet", "low", "high"), [(True, 0.03, 0.25), (False, -0.3, 0.6)])
def test_drilling_on_a_perfect_display_reaches_the_depth(quiet, low, high):
    """Without tremor and drift the overshoot is the feed during the delay (0.5 mm/s ×
    0.22 s ≈ 0.11 mm) plus a little coasting; tremor and drift add their share."""
    cfg = HandConfig(**QUIET) if quiet else HandConfig()
    hand = SimulatedHand(_start(), D, cfg, np.random.default_rng(4), DT, duration=60.0)
    trace = _drive(hand, 60.0)
    assert hand.done
    order = [p for _, p in hand.phase_log]
    assert order == [Phase.REST, Phase.APPROACH, Phase.ENTRY, Phase.ALIGN, Phase.DRILL,
                     Phase.DWELL, Phase.RETRACT, Phase.DONE]  # fmt: skip
    tips = np.array([T[:3, 3] for _, T in trace])
    assert np.all(np.isfinite(tips))
    k = int(np.argmax(tips[:, 2]))
    assert D + low * MM < tips[k, 2] < D + high * MM
    assert math.hypot(*tips[k, :2]) < 0.5 * MM
    drill = dict((p, t) for t, p in hand.phase_log)
    duration = drill[Phase.DWELL] - drill[Phase.DRILL]
    assert 8.0 < duration < 20.0  # ~1 mm/s, slower at the end
    assert trace[-1][1][2, 3] < 0.0  # retracted out of the hole


def test_lost_tracking_stops_the_feed_and_holds():
    cfg = HandConfig(**QUIET)

    def run(lost):
        hand = SimulatedHand(_start(), D, cfg, np.random.default_rng(5), DT, duration=60.0)
        return hand, _drive(hand, 60.0, lost)

    hand, trace = run(lambda t: False)
    t_drill = next(t for t, p in hand.phase_log if p is Phase.DRILL)
    window = (t_drill + 3.0, t_drill + 5.0)

    def depth_change(tr, a, b):
        z = {round(t * FPS): T[2, 3] for t, T in tr}
        return z[round(b * FPS)] - z[round(a * FPS)]

    free = depth_change(trace, window[0] + 0.5, window[1])
    hand_l, trace_l = run(lambda t: window[0] <= t < window[1])
    held = depth_change(trace_l, window[0] + 0.5, window[1])
    assert free > 1.0 * MM
    assert abs(held) < 0.05 * MM
    assert hand_l.done  # it resumes and finishes once tracking is back


def test_randomized_surgeons_are_seeded_and_in_range():
    a = HandConfig.randomized(np.random.default_rng(9))
    assert a == HandConfig.randomized(np.random.default_rng(9))
    for seed in range(20):
        c = HandConfig.randomized(np.random.default_rng(seed))
        assert 0.15 <= c.reaction_delay <= 0.25 and 1.0 <= c.bandwidth_hz <= 2.0
        assert 0.1 * MM <= c.tremor_rms <= 0.2 * MM and 0.1 * MM <= c.drift_rms <= 0.5 * MM
    assert HandConfig.randomized(np.random.default_rng(0), feed_rate=2e-3).feed_rate == 2e-3


def test_bad_values_are_refused():
    with pytest.raises(InputError, match=r"HandConfig\.reaction_delay: got -0\.1"):
        HandConfig(reaction_delay=-0.1)
    with pytest.raises(InputError, match=r"HandConfig\.bandwidth_hz"):
        HandConfig(bandwidth_hz=0.0)
    with pytest.raises(InputError, match="tremor ≤ 2 mm"):
        HandConfig(tremor_rms=0.15)  # mm given as m
    with pytest.raises(InputError, match="tremor_band"):
        HandConfig(tremor_band=(12.0, 8.0))
    with pytest.raises(InputError, match="planned_depth"):
        SimulatedHand(_start(), 10.5, HandConfig())
    with pytest.raises(InputError, match="dt"):
        SimulatedHand(_start(), D, HandConfig(), dt=0.1)
    hand = SimulatedHand(_start(), D, HandConfig(), duration=1.0)
    with pytest.raises(InputError, match="guidance: got dict"):
        hand.see(0.0, 0.02, {"status": "ok"}, T_CAM_PATH)
