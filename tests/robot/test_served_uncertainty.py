"""robot.served_uncertainty: the served tip's covariance from its terms, known answers."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from navigation.guidance.uncertainty import registration_covariance
from navigation.markers.geometry import default_markers
from navigation.markers.pose import MarkerPose, MarkerStatus
from navigation.tracking.pose_filter import PoseFilter
from navigation.vision.camera import bumblebee2
from planning.errors import InputError
from planning.se3 import from_rotvec, invert, make_transform
from robot.served_uncertainty import (
    SERVED_SOURCES,
    RegistrationInputs,
    ServedTipUncertainty,
    ServedUncertaintyConfig,
    _ema_ratio,
)
from robot.tip_fusion import FusionConfig, TipCrossCheck
from robot.tracked_axis import ChainCalibration

MARKERS = {m.name: m for m in default_markers()}
ROLES = {"tool": MARKERS["T"], "patient": MARKERS["L"]}
FIDUCIALS = np.array([[0.0, 0.0, 0.0], [0.03, 0.0, 0.0], [0.0, 0.04, 0.0], [0.01, 0.01, 0.02]])


def _check(t: float, used: bool = True) -> TipCrossCheck:
    z = np.zeros(3)
    return TipCrossCheck(t, z, z, 0.0, z, 0.0, used)


def _fused(frames: int, period: float = 1 / 48, frozen: bool = False) -> SimpleNamespace:
    return SimpleNamespace(
        history=[_check(k * period) for k in range(frames)],
        config=FusionConfig(tau=0.5),
        initialized=frames > 0,
        frozen=frozen,
        T_tool_tip=make_transform(None, (0.0, 0.0, 0.09)),
        tracked=SimpleNamespace(feed=SimpleNamespace(period=period)),
    )


def _tracked(T_cam_tool, T_cam_patient, frames: int = 200):
    f = PoseFilter(0.2, 0.005, ROLES["patient"].leds.mean(axis=0), alpha_ray=0.1)
    for k in range(frames):
        f.update(T_cam_patient, k / 48)
    poses = {
        "tool": MarkerPose("T", MarkerStatus.OK, T_cam_tool),
        "patient": MarkerPose("L", MarkerStatus.OK, T_cam_patient),
    }
    T_ct_patient = from_rotvec((0.1, -0.2, 0.3), (0.01, 0.02, -0.03))
    T_ct_path = from_rotvec((math.pi, 0.0, 0.0), (0.005, 0.01, 0.0))
    calib = ChainCalibration(np.eye(4), np.eye(4), T_ct_patient, T_ct_path)
    return SimpleNamespace(
        last_frame=SimpleNamespace(poses=poses),
        T_cam_patient=lambda t: f.predict(t),
        chain=SimpleNamespace(calib=calib),
        T_base_cam=np.eye(4),
        patient=f,
        noise=None,
        tool_role="tool",
        patient_role="patient",
    )


T_CAM_TOOL = from_rotvec((2.8, 0.2, 0.0), (0.02, 0.0, 0.6))


def _scene(frames=200, R_reg=None, config=None, frozen=False, T_reg=T_CAM_TOOL):
    T_cam_tool = T_CAM_TOOL
    T_cam_patient = from_rotvec((3.0, 0.0, 0.1), (-0.02, 0.01, 0.62))
    tr = _tracked(T_cam_tool, T_cam_patient)
    fu = _fused(frames, frozen=frozen)
    reg = RegistrationInputs(FIDUCIALS, np.full(4, 0.05e-3), 30, R_reg, T_reg)
    u = ServedTipUncertainty(tr, fu, ROLES, bumblebee2(), reg, config=config)
    return u, tr, fu, T_cam_tool, T_cam_patient


def test_the_fusion_filter_ratio_is_one_at_the_first_frame_and_a_over_2_minus_a_in_steady_state():
    assert _ema_ratio(_fused(1)) == 1.0
    assert _ema_ratio(_fused(0)) == math.inf
    a = 1.0 - math.exp(-(1 / 48) / 0.5)
    assert _ema_ratio(_fused(2000)) == pytest.approx(a / (2.0 - a), rel=1e-9)
    skipped = _fused(3)
    skipped.history[1] = skipped.history[1]._replace(used=False)  # an outlier not folded in
    # the fusion's step after a gap is one frame period (FusedAxis._fold), the replay's too
    assert _ema_ratio(skipped) == pytest.approx((1 - a) ** 2 + a * a, rel=1e-12)


def test_the_fle_adds_the_seating_spec_the_jitter_of_the_means_and_the_ct():
    reg = RegistrationInputs(FIDUCIALS, np.array([0.3e-3, 0.4e-3]), 25)
    cfg = ServedUncertaintyConfig(seating_spec=0.1e-3, ct_fle=0.2e-3)
    want = math.sqrt(3 * 0.1e-3**2 + (0.09e-6 + 0.16e-6) / 2 / 25 + 0.2e-3**2)
    assert reg.fle_rms(cfg) == pytest.approx(want, rel=1e-12)


def test_the_covariance_is_the_sum_of_its_terms_and_the_registration_term_is_the_layouts():
    u, tr, fu, T_ct, _ = _scene()
    unc = u.at(200 / 48)
    assert set(unc.sources) == set(SERVED_SOURCES)
    np.testing.assert_allclose(unc.cov, sum(unc.sources.values()), atol=1e-18)
    for k, v in unc.sources.items():
        assert np.all(np.linalg.eigvalsh(v) >= -1e-18), k
    calib = tr.chain.calib
    tip_cam = (T_ct @ fu.T_tool_tip)[:3, 3]
    tip_ct = (calib.T_ct_patient @ invert(tr.T_cam_patient(200 / 48)) @ np.append(tip_cam, 1))[:3]
    R = calib.T_ct_path[:3, :3].T
    want = R @ registration_covariance(FIDUCIALS, tip_ct, u.fle) @ R.T
    np.testing.assert_allclose(unc.sources["registration"], want, rtol=1e-9, atol=1e-20)
    assert np.all(unc.sources["fusion"] == 0.0)  # not held


def test_the_tool_term_shrinks_by_the_fusion_filter_and_the_tip_calibration_cancels_with_the_registration():
    u1, *_ = _scene(frames=1)
    u2, *_ = _scene(frames=400)
    t1, t2 = u1.at(200 / 48).sources["tool"], u2.at(200 / 48).sources["tool"]
    a = 1.0 - math.exp(-(1 / 48) / 0.5)
    assert np.trace(t2) / np.trace(t1) == pytest.approx(a / (2 - a), rel=1e-6)
    # the tool digitized the fiducials at the orientation it has now: its calibration cancels
    _, _, _, T_ct, T_cp = _scene()
    R_now = T_cp[:3, :3].T @ T_ct[:3, :3]
    u_same, *_ = _scene(R_reg=R_now)
    assert np.abs(u_same.at(200 / 48).sources["tip_calibration"]).max() < 1e-24
    u_sep, *_ = _scene(R_reg=None)  # a separate digitizer: the full divot tolerance
    tip = u_sep.at(200 / 48).sources["tip_calibration"]
    assert np.trace(tip) == pytest.approx(3 * 0.05e-3**2, rel=1e-9)


def test_the_led_bias_map_is_the_sandwich_and_cancels_at_the_registrations_view():
    from navigation.tracking.pose_covariance import point_covariance, pose_covariance

    u, _, fu, T_ct, _ = _scene(T_reg=None)  # no registration view: the full term
    B = u.tip_bias_map(T_ct, fu.T_tool_tip)
    leds = ROLES["tool"].leds @ T_ct[:3, :3].T + T_ct[:3, 3]
    W = u.noise.weights(leds)
    s2 = 0.05e-3**2
    sandwich = pose_covariance(leds, W, np.repeat(np.eye(3)[None] * s2, len(leds), 0))
    tip_cam = (T_ct @ fu.T_tool_tip)[:3, 3]
    R = T_ct[:3, :3]
    np.testing.assert_allclose(
        s2 * R @ B @ B.T @ R.T, point_covariance(sandwich, tip_cam), rtol=1e-9, atol=1e-22
    )
    full = u.at(200 / 48).sources["tool"]
    same, *_ = _scene()  # digitized from the view it has now
    turned, *_ = _scene(T_reg=T_ct @ from_rotvec((0.0, 0.0, 1.2)))  # rolled 69° since
    t_same, t_turned = same.at(200 / 48).sources["tool"], turned.at(200 / 48).sources["tool"]
    assert np.trace(t_same) < 0.05 * np.trace(full)  # only the filtered noise is left
    assert np.trace(t_same) < np.trace(t_turned)


def test_a_held_correction_adds_the_stated_arm_terms_over_the_travel():
    cfg = ServedUncertaintyConfig(held_sigma=0.02e-3, held_drift=0.01)
    u, *_ = _scene(config=cfg, frozen=True)
    p0 = np.array([0.1, 0.2, 0.3])
    assert np.trace(u.at(4.0, p0).sources["fusion"]) == pytest.approx(3 * 0.02e-3**2)
    held = u.at(4.1, p0 + np.array([0.0, 0.0, 0.004])).sources["fusion"]  # 4 mm deeper
    assert held[0, 0] == pytest.approx((0.02e-3 + 0.01 * 0.004) ** 2)


def test_a_held_correction_states_the_deflection_under_the_measured_load():
    """σ = held_compliance · |F| per axis, added to the held terms; nothing while not held."""
    cfg = ServedUncertaintyConfig(held_compliance=2e-5)
    u, *_ = _scene(config=cfg, frozen=True)
    p0 = np.array([0.1, 0.2, 0.3])
    held = u.at(4.0, p0, load=15.0).sources["fusion"]
    np.testing.assert_allclose(np.diag(held), (2e-5 * 15.0) ** 2)
    assert np.trace(u.at(4.0, p0, load=0.0).sources["fusion"]) == 0.0
    free, *_ = _scene(config=cfg, frozen=False)
    assert np.all(free.at(4.0, p0, load=15.0).sources["fusion"] == 0.0)


def test_a_moving_tip_adds_the_clock_offsets_bias_along_its_mean_velocity():
    u, tr, fu, *_ = _scene(frames=0)
    v = np.array([0.03, 0.0, -0.01])  # [m/s, base = cam here]
    fu.history = [
        TipCrossCheck(k / 48, np.zeros(3), v * k / 48, 0.0, np.zeros(3), 0.0, True)
        for k in range(300)
    ]
    fu.initialized = True
    unc = u.at(300 / 48)
    calib = tr.chain.calib
    R = calib.T_ct_path[:3, :3].T @ calib.T_ct_patient[:3, :3] @ tr.T_cam_patient(0.0)[:3, :3].T
    want = 3e-3**2 * np.outer(R @ v, R @ v)
    np.testing.assert_allclose(unc.sources["fusion"], want, rtol=1e-4, atol=1e-20)  # filter settled


def test_bad_specifications_and_markers_are_refused():
    with pytest.raises(InputError, match="sigma_px"):
        ServedUncertaintyConfig(sigma_px=0.0)
    with pytest.raises(InputError, match="held_drift"):
        ServedUncertaintyConfig(held_drift=-1.0)
    with pytest.raises(InputError, match="held_compliance"):
        ServedUncertaintyConfig(held_compliance=float("nan"))
    u, tr, fu, *_ = _scene()
    with pytest.raises(InputError, match="markers"):
        ServedTipUncertainty(tr, fu, {"tool": ROLES["tool"]}, bumblebee2(), u.registration)


def test_no_prediction_before_the_fusion_has_a_frame():
    u, *_ = _scene(frames=0)
    assert u.at(1.0) is None
