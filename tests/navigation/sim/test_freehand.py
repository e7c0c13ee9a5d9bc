"""A short seeded freehand session with the tracker in the loop: realistic deviations, the
guidance really comes from tracked images through the calibrated chain, and an occluded
camera stops the drilling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from navigation.guidance.guide import GuidanceStatus
from navigation.guidance.navigator import MarkerFilter
from navigation.sim.calibration import CalibrationConfig, calibrate
from navigation.sim.freehand import FreehandConfig, Occlusion, run_session, start_pose
from navigation.sim.patient_motion import PatientMotion
from navigation.sim.world import SimWorld
from planning import se3
from planning.errors import InputError
from planning.phantom import make_phantom

MM = 1e-3
SEED = 11


@pytest.fixture(scope="module")
def phantom():
    return make_phantom()


def _world(phantom):
    return SimWorld.default(SEED, PatientMotion.typical(SEED), phantom=phantom)


@pytest.fixture(scope="module")
def calibration(phantom):
    return calibrate(_world(phantom), np.random.default_rng(SEED))


@pytest.fixture(scope="module")
def session(phantom, calibration):
    return run_session(_world(phantom), seed=SEED, calibration=calibration)


def test_calibration_is_estimated_not_copied(phantom, calibration):
    world = _world(phantom)
    assert 0.0 < calibration.tip_error < 1.5 * MM
    assert 0.0 < calibration.target_error < 1.5 * MM
    assert calibration.axis_error == pytest.approx(math.radians(0.25))
    assert not np.allclose(calibration.T_tool_tip, world.T_tool_tip)
    assert not np.allclose(calibration.T_ct_patient, world.T_ct_patient)
    assert calibration.registration.fre < 1.0 * MM
    assert calibration.tool_pivot.rms < 2.0 * MM


def test_session_drills_with_realistic_freehand_deviations(session):
    assert session.completed and session.deviation is not None
    d = session.deviation
    values = [d.entry, d.apex, d.angle, d.depth, d.lateral_entry, d.lateral_apex]
    assert np.all(np.isfinite(values))
    assert d.entry < 1.5 * MM
    assert d.apex < 2.5 * MM
    assert d.angle < math.radians(7.0)  # dynamic navigation: 3.8° ± 2° (seeded draw: 5.8°)
    assert abs(d.depth) < 1.5 * MM
    assert d.achieved_depth > 8.0 * MM  # it did drill
    phases = [p for _, p in session.phases]
    assert phases == ["rest", "approach", "entry", "align", "drill", "dwell", "retract", "done"]
    assert 10.0 < session.duration < 35.0
    # a single frame may miss the patient marker on centroid noise alone (seed 11 since the
    # markers are characterised: one frame of 851, the same with the design geometry)
    assert (
        session.frames_lost <= 2 and session.frames_tracked == session.frames - session.frames_lost
    )
    assert np.all(np.isfinite(session.tip_path_ct))


def test_the_tracker_was_in_the_loop(phantom, session):
    """The display's tip is the tracked one: it differs from the truth by tracking noise
    (jittering frame to frame) plus the calibration bias — never the truth itself."""
    err = session.tracking_error()
    assert len(err) == session.frames_tracked
    assert np.all(err > 1e-6)
    assert 0.3 * MM < float(np.mean(err)) < 5.0 * MM
    shown = [f for f in session.trace if f.T_ct_tip_tracked is not None]
    tracked = np.array([f.T_ct_tip_tracked[:3, 3] for f in shown])
    true = np.array([f.T_ct_tip_true[:3, 3] for f in shown])
    jitter = np.linalg.norm(np.diff(tracked, axis=0), axis=1)
    motion = np.linalg.norm(np.diff(true, axis=0), axis=1)
    assert np.median(jitter) > 3 * np.median(motion)
    T_ct_path = phantom.plan.implant().T_ct_path
    for f in session.trace[::50]:
        g = f.guidance
        assert g.status is GuidanceStatus.OK and g.figures is not None
        assert f.poses["tool"].timestamp == pytest.approx(f.t)  # from this frame's image
        np.testing.assert_allclose(f.T_ct_tip_tracked, T_ct_path @ g.T_path_tip, atol=1e-12)
        assert g.figures.depth == pytest.approx(g.T_path_tip[2, 3])


def test_an_occluded_camera_stops_the_drilling(phantom, calibration, session):
    """The same seeded session with the handpiece hidden for 1.5 s while drilling: the
    guidance is lost for those frames and the hand holds (no deeper)."""
    t_drill = next(t for t, p in session.phases if p == "drill")
    start, end = t_drill + 1.5, t_drill + 3.0
    cfg = FreehandConfig(occlusions=(Occlusion(start, end, "tool"),), max_time=end + 0.2)
    occ = run_session(_world(phantom), cfg, seed=SEED, calibration=calibration)
    lost = [f for f in occ.trace if not f.guidance.valid]
    assert abs(len(lost) - 1.5 * 48) <= 3
    assert all(start <= f.t < end + 0.1 for f in lost)
    assert all(f.guidance.status is not GuidanceStatus.OK for f in lost)

    T_path_ct = se3.invert(phantom.plan.implant().T_ct_path)

    def depth_at(result, t):
        """The true tip depth along the planned axis at the frame nearest ``t``."""
        f = min(result.trace, key=lambda f: abs(f.t - t))
        return float(se3.apply(T_path_ct, f.T_ct_tip_true[:3, 3])[2])

    held = depth_at(occ, end) - depth_at(occ, start + 0.5)
    free = depth_at(session, end) - depth_at(session, start + 0.5)
    assert free > 0.5 * MM
    # tremor and the hand's drift only (0.25 mm RMS over 2 s): seeds spread it ±0.2 mm
    assert held < 0.3 * MM and held < 0.4 * free
    # identical up to the occlusion: the same seeds, the same world
    a = next(f for f in occ.trace if f.t >= start - 0.5)
    b = next(f for f in session.trace if f.t >= start - 0.5)
    np.testing.assert_allclose(a.T_ct_tip_true, b.T_ct_tip_true, atol=1e-12)


def test_start_poses_keep_the_handpiece_in_view(phantom):
    world = _world(phantom)
    rng = np.random.default_rng(0)
    cfg = FreehandConfig()
    for _ in range(10):
        T = start_pose(world, rng, cfg)
        d = se3.apply(se3.invert(world.T_cam_path(0.0)), T[:3, 3])
        assert -0.04 < d[2] < -0.015  # above the entry
        pl, pr = world.rig.project(world.leds({"tool": world.T_cam_tool(T)})[0])
        assert world.rig.left.in_image(pl).all() and world.rig.right.in_image(pr).all()


def test_bad_settings_are_refused(phantom):
    with pytest.raises(InputError, match="camera_fps"):
        FreehandConfig(camera_fps=5.0)
    with pytest.raises(InputError, match="substeps"):
        FreehandConfig(substeps=0)
    with pytest.raises(InputError, match="occlusions"):
        FreehandConfig(occlusions=(Occlusion(2.0, 1.0),))
    with pytest.raises(InputError, match="bone_compliance"):
        FreehandConfig(bone_compliance=1.5)
    with pytest.raises(InputError, match="pivot_frames"):
        CalibrationConfig(pivot_frames=3)
    with pytest.raises(InputError, match="world: got str"):
        run_session("world")


def test_the_predicted_uncertainty_holds_the_truth(session):
    """The per-frame 95 % ellipsoid of the display (tracking, tip calibration, registration;
    estimated from what the system measured, not from the truth) holds the true display
    error in most frames, and its RMS is the observed one within a factor of two."""
    cov = session.coverage_95()
    assert 0.8 <= cov <= 1.0
    err = session.tracking_error()
    pred = np.array([f.uncertainty.rms for f in session.trace if f.uncertainty is not None])
    ratio = float(np.sqrt(np.mean(err**2)) / np.mean(pred))
    assert 0.5 < ratio < 2.0
    assert session.entry_covered() in (True, False)
    d = session.to_dict()
    assert d["coverage_95_frames"] == pytest.approx(cov)


def test_filtering_the_patient_marker_steadies_the_display(phantom, calibration, session):
    """The patient moves slowly: an α-β filter on its marker removes most of the display's
    error from that marker's rotation noise (its largest source, raw)."""
    assert FreehandConfig().patient_filter == MarkerFilter()  # the default
    raw = run_session(
        _world(phantom), FreehandConfig(patient_filter=None), seed=SEED, calibration=calibration
    )
    filtered = session
    raw_err, f_err = raw.tracking_error(), filtered.tracking_error()
    assert np.mean(f_err) < 0.75 * np.mean(raw_err)
    assert np.percentile(f_err, 95) < 0.75 * np.percentile(raw_err, 95)
    assert raw.completed and raw.frames_lost == 0
    assert 0.8 <= raw.coverage_95() <= 1.0  # the prediction holds unfiltered too
