"""The simulated operating field: its ground truth obeys eq. 1, it renders what the tracker
sees (markers in view, facing, noise as configured), and it refuses bad requests."""

from __future__ import annotations

import math

import numpy as np
import pytest

from navigation.guidance.chain import TransformChain
from navigation.markers.pose import MarkerStatus
from navigation.sim.layout import jaw_rest_pose
from navigation.sim.patient_motion import PatientMotion
from navigation.sim.world import SimWorld
from planning import se3
from planning.errors import InputError
from planning.phantom import make_phantom

MM = 1e-3


@pytest.fixture(scope="module")
def phantom():
    return make_phantom()


@pytest.fixture
def world(phantom):
    motion = PatientMotion(drift_velocity=(2e-5, 0, 0), breathing_amplitude=(0, 1e-4, 0))
    return SimWorld.default(seed=3, motion=motion, phantom=phantom)


def _tool_at(world, t, depth):
    return world.T_cam_tool(world.T_cam_ct(t) @ world.T_ct_tip_working(depth))


def test_the_world_rests_in_the_layout(world):
    """The layout itself: test_layout."""
    np.testing.assert_allclose(world.T_cam_ct(0.0), world.T_cam_jaw0)
    np.testing.assert_array_equal(world.T_cam_jaw0, jaw_rest_pose(world.implant))


@pytest.mark.parametrize("t", [0.0, 2.5, 9.0])
@pytest.mark.parametrize("depth", [-0.02, 0.0, 0.0105])
def test_ground_truth_obeys_the_chain(world, t, depth):
    """eq. 1 with the TRUE registration and tip gives back the working pose in ``path``."""
    chain = TransformChain(world.implant.T_ct_path, world.T_ct_patient, world.T_tool_tip)
    T = chain.T_path_tip(world.T_cam_patient(t), _tool_at(world, t, depth))
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.0, depth], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [0.0, 0.0, 1.0], atol=1e-12)


def test_markers_are_in_view_and_face_the_camera(world):
    for depth in (-0.03, 0.0, 0.0105):
        poses = {"patient": world.T_cam_patient(0.0), "tool": _tool_at(world, 0.0, depth)}
        for role, T in poses.items():
            pl, pr = world.rig.project(world.leds({role: T})[0])
            assert world.rig.left.in_image(pl, 30).all() and world.rig.right.in_image(pr, 30).all()
            to_cam = -T[:3, 3] / np.linalg.norm(T[:3, 3])
            assert math.degrees(se3.angle_between(T[:3, 2], to_cam)) < 20.0


def test_rendered_frames_track_to_the_truth(world):
    tracker = world.tracker()
    errs = {"patient": [], "tool": []}
    for k in range(12):
        t = k / 48.0
        T_tool = _tool_at(world, t, -0.004)
        res = tracker.process(world.render(t, {"tool": T_tool}))
        for role, T in (("patient", world.T_cam_patient(t)), ("tool", T_tool)):
            mp = res.markers[world.marker_name(role)]
            assert mp.status is MarkerStatus.OK
            errs[role].append(np.linalg.norm(mp.T_cam_marker[:3, 3] - T[:3, 3]))
    for role, e in errs.items():
        assert 0.0 < np.mean(e) < 1.0 * MM, role  # noisy, but not wrong


def test_centroid_noise_sets_the_pose_scatter(phantom):
    def depth_sd(noise):
        w = SimWorld.default(seed=5, phantom=phantom, centroid_noise_px=noise)
        tracker = w.tracker()
        T = _tool_at(w, 0.0, -0.004)
        z = [tracker.process(w.render(k / 48, {"tool": T})).markers["T"].T_cam_marker[2, 3]
             for k in range(25)]  # fmt: skip
        return float(np.std(z))

    quiet, noisy = depth_sd(0.0), depth_sd(0.1)
    # 0.1 px per camera at ~0.52 m with a 120 mm baseline: ~0.4 mm per LED, ~0.2 mm a pose
    assert 0.08 * MM < noisy < 0.5 * MM
    assert quiet < 0.25 * noisy


def test_centroid_noise_is_the_cameras(phantom):
    """The world's centroid noise is the camera's per-image spot noise; they cannot disagree."""
    import dataclasses

    w = SimWorld.default(seed=11, phantom=phantom, centroid_noise_px=0.07)
    assert w.camera.config.centroid_noise_px == 0.07
    with pytest.raises(InputError, match="centroid_noise_px"):
        dataclasses.replace(w, centroid_noise_px=0.1)


def test_occlusion_and_without_patient(world):
    tracker = world.tracker()
    T = _tool_at(world, 0.0, 0.0)
    res = tracker.process(world.render(0.0, {"tool": T}, occluded={"tool": [0, 1, 2, 3, 4]}))
    assert not res.markers["T"].has_pose and res.markers["L"].status is MarkerStatus.OK
    res = tracker.process(world.render(0.0, {"tool": T}, with_patient=False))
    assert not res.markers["L"].has_pose and res.markers["T"].has_pose


def test_pivot_poses_keep_the_tip_in_the_divot(world):
    rng = np.random.default_rng(0)
    for role, T_marker_tip in (("tool", world.T_tool_tip), ("digitizer", world.T_digitizer_dtip)):
        poses = world.pivot_poses(role, 30, rng, math.radians(25.0))
        tips = np.array([(P @ T_marker_tip)[:3, 3] for P in poses])
        np.testing.assert_allclose(tips, np.repeat(tips[:1], len(tips), axis=0), atol=1e-12)
        angles = [se3.rotation_distance(poses[0], P) for P in poses]
        assert math.radians(10.0) < max(angles) <= math.radians(50.0) + 1e-9


def test_digitizer_pose_puts_the_tip_on_the_point(world):
    p = world.phantom.plan.fiducials["PLM2"]
    T = world.digitizer_pose_at(p, 4.0, np.random.default_rng(1))
    tip_cam = (T @ world.T_digitizer_dtip)[:3, 3]
    np.testing.assert_allclose(se3.apply(se3.invert(world.T_cam_ct(4.0)), tip_cam), p, atol=1e-12)


def test_with_plan_moves_only_the_plan(world):
    imp = world.implant
    shift = np.array([0.0, 1e-3, 0.0])
    moved = type(imp)(imp.site, imp.entry + shift, imp.apex + shift, imp.diameter)
    w2 = world.with_plan(moved)
    np.testing.assert_allclose(w2.implant.entry, imp.entry + shift)
    np.testing.assert_array_equal(w2.T_cam_jaw0, world.T_cam_jaw0)
    np.testing.assert_array_equal(world.implant.entry, imp.entry)  # the original is untouched


def test_bad_requests_are_refused(world):
    T = _tool_at(world, 0.0, 0.0)
    with pytest.raises(InputError, match="T_cam_marker: got drill, expected tool / patient"):
        world.render(0.0, {"drill": T})
    with pytest.raises(InputError, match=r"occluded\['tool'\]: got 7, expected LED indices 0..4"):
        world.render(0.0, {"tool": T}, occluded={"tool": [7]})
    with pytest.raises(InputError, match=r"occluded\['digitizer'\]"):
        world.render(0.0, {"tool": T}, occluded={"digitizer": [0]})
    with pytest.raises(InputError, match="t: got nan"):
        world.render(float("nan"), {"tool": T})
    with pytest.raises(InputError, match=r"role: got patient, expected tool \| digitizer"):
        world.pivot_poses("patient", 10, np.random.default_rng(0))
    with pytest.raises(InputError, match="n: got 2"):
        world.pivot_poses("tool", 2, np.random.default_rng(0))
    with pytest.raises(InputError, match="implant: got str"):
        world.with_plan("36")
    with pytest.raises(InputError, match="centroid_noise_px"):
        SimWorld.default(phantom=world.phantom, centroid_noise_px=-0.1)
    with pytest.raises(InputError, match="role: got drill"):
        world.marker_name("drill")
