"""The truth records and the error budget on synthetic data: a controller that follows a
tracked axis shifted by a known registration error gets that error attributed to the
registration, not to control."""

import numpy as np
import pytest

from planning.outcome import HoleDeviation
from planning.plan import Implant
from robot.loop import TickLog
from robot.sim.budget import AxisRecord, TruthRecorder, error_budget
from robot.supervisor import State

DEPTH = 0.01


def implant() -> Implant:
    return Implant.from_axis(36, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.011, 0.004, DEPTH)


def test_a_registration_offset_is_the_registration_term():
    imp = implant()
    shift = np.array([2e-4, 0.0, 0.0])  # the used chain is 0.2 mm off; the true one is not
    times = np.linspace(0.0, 1.0, 11)
    tip = np.array([shift + np.array([0.0, 0.0, DEPTH * (t - 0.1)]) for t in times])
    used = [AxisRecord(t, shift.copy(), shift + np.array([0.0, 0.0, DEPTH])) for t in times]
    true = [AxisRecord(t, np.zeros(3), np.array([0.0, 0.0, DEPTH])) for t in times]
    records = {"used": used, "true_registration": true, "tracking_only": true}
    dev = HoleDeviation(*(0.0,) * 6, False, tip[1].copy(), tip[-1].copy(), tip[-1][2], DEPTH)
    b = error_budget(records, tip, times, imp, dev, depth_margin=1e-4)
    assert b["registration_entry_mm"] == pytest.approx(0.2)
    assert b["tracking_entry_mm"] == pytest.approx(0.0, abs=1e-12)
    assert b["control_entry_mm"] == pytest.approx(0.0, abs=1e-12)
    assert b["depth_margin_mm"] == pytest.approx(0.1)
    assert error_budget({}, tip, times, imp, dev, 1e-4) == {}


class _Tracked:
    """What the recorder reads of a tracker: the frame count and each chain's axis."""

    def __init__(self) -> None:
        self.frames = 0
        self.diagnostics = {"tracking_only": None}

    def axis(self, t, name=None):
        T = np.eye(4)
        T[0, 3] = 1e-3 if name is None else 0.0
        return T


def test_the_recorder_keeps_the_true_tip_and_records_on_new_frames():
    T_jaw_ct = np.eye(4)
    T_jaw_ct[:3, 3] = (0.0, 0.0, 0.1)
    rec = TruthRecorder(T_jaw_ct, DEPTH)
    tracked = _Tracked()
    for k, state in enumerate((State.APPROACH, State.ALIGN, State.ALIGN, State.DRILL)):
        tracked.frames += k % 2  # a new frame every other tick
        lg = TickLog(k * 1e-3, state, 0.0, 0.0, 0.0, np.zeros(7), 0.0)
        rec.tick(lg, np.eye(4), np.array([0.0, 0.0, 0.1 + k * 1e-4]), tracked)
    np.testing.assert_allclose(rec.tip_ct[:, 2], [0.0, 1e-4, 2e-4, 3e-4], atol=1e-15)
    np.testing.assert_allclose(rec.times, [0.0, 1e-3, 2e-3, 3e-3])
    assert len(rec.hole_path()) == 3  # from the first align tick
    assert [r.t for r in rec.records["used"]] == [1e-3, 3e-3]  # approach is not recorded
    assert rec.records["used"][0].entry[0] == pytest.approx(1e-3)
    np.testing.assert_allclose(rec.records["tracking_only"][0].apex, [0.0, 0.0, DEPTH - 0.1])


def test_guidance_records_put_the_served_and_the_true_tip_in_the_path_frame():
    from navigation.guidance.uncertainty import TipUncertainty
    from robot.sim.budget import display_figures

    T_jaw_ct = np.eye(4)
    T_jaw_ct[:3, 3] = (0.0, 0.0, 0.1)
    T_ct_path = np.eye(4)
    T_ct_path[:3, 3] = (0.01, 0.0, 0.0)
    rec = TruthRecorder(T_jaw_ct, DEPTH)
    T_base_path = np.eye(4)
    T_base_path[:3, 3] = (0.01, 0.0, 0.1)  # the axis given: exactly the true one
    unc = TipUncertainty(np.eye(3) * (0.1e-3) ** 2, {})
    for k, (d_served, d_true) in enumerate([(-2e-3, -2e-3), (0.0, 0.1e-3), (1e-3, 1.5e-3)]):
        served = np.array([0.01, 0.0, 0.1 + d_served])
        true = np.array([0.01, 0.0, 0.1 + d_true])
        r = rec.guidance(k * 0.02, T_base_path, served, np.eye(4), true, T_ct_path, unc)
        np.testing.assert_allclose(r.served, [0.0, 0.0, d_served], atol=1e-15)
        np.testing.assert_allclose(r.true, [0.0, 0.0, d_true], atol=1e-15)
    fig = display_figures(rec.guidance_records)
    assert fig["display_error_mm_mean"] == pytest.approx((0.0 + 0.1 + 0.5) / 3)
    assert fig["errors_mm"] == pytest.approx([0.0, 0.1, 0.5])
    # inside the 95 % ellipsoid when |e| ≤ √7.81 · 0.1 mm = 0.28 mm: the first two
    assert fig["coverage_95_frames"] == pytest.approx(2 / 3)
    assert fig["entry_covered"] is True and fig["entry_error_mm"] == pytest.approx(0.1)
    assert fig["predicted_rms_mm_mean"] == pytest.approx(0.1 * np.sqrt(3))
    # the entry frame's figures: its error in path, e²/σ² = 1 (0.1 mm against 0.1 mm per axis)
    entry = fig["entry"]
    assert entry["error_path_mm"] == pytest.approx([0.0, 0.0, -0.1])
    assert entry["mahalanobis2"] == pytest.approx(1.0) and entry["t_s"] == pytest.approx(0.02)
    assert entry["predicted_rms_mm"] == pytest.approx(0.1 * np.sqrt(3))
    assert display_figures([]) == {}
