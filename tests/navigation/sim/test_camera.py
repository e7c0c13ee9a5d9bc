"""Simulated IR stereo camera: spots, emission cone, occlusion, noise, strays, chessboards."""

import cv2
import numpy as np
import pytest

from navigation.sim.camera import (
    SimCameraConfig,
    SimulatedSource,
    SimulatedStereoCamera,
    chessboard_poses,
)
from navigation.vision.blobs import BlobConfig, detect_blobs, detect_blobs_pair
from navigation.vision.camera import bumblebee2
from navigation.vision.stereo import match_and_triangulate
from planning.errors import InputError, ShapeError, TransformError

TOWARD = np.array([0.0, 0.0, -1.0])  # an LED normal facing the rig


@pytest.fixture(scope="module")
def rig():
    return bumblebee2()


def test_deterministic_and_seeded(rig):
    leds = np.array([[0.0, 0.0, 0.5], [0.03, 0.01, 0.55]])
    a = SimulatedStereoCamera(rig, seed=7).render(leds, stray=2)
    b = SimulatedStereoCamera(rig, seed=7).render(leds, stray=2)
    c = SimulatedStereoCamera(rig, seed=8).render(leds, stray=2)
    np.testing.assert_array_equal(a.left, b.left)
    np.testing.assert_array_equal(a.right, b.right)
    assert not np.array_equal(a.left, c.left)
    assert a.left.dtype == np.uint8 and a.left.shape == (480, 640)


def test_emission_cone(rig):
    cam = SimulatedStereoCamera(rig, SimCameraConfig(read_noise=0.0, shot_noise=False))
    led = np.array([[0.06, 0.0, 0.5]])  # between the two cameras' axes
    for angle_deg, drawn in ((0, True), (60, True), (80, False), (180, False)):
        a = np.radians(angle_deg)
        normal = np.array([[np.sin(a), 0.0, -np.cos(a)]])
        frame = cam.render(led, normal)
        assert (frame.left.max() > 100) == drawn, angle_deg
        assert (frame.right.max() > 100) == drawn, angle_deg
    # omnidirectional when no normals are given
    assert cam.render(led).left.max() > 100
    # an LED turned towards the right camera: seen by the right one only
    left_dir = -led[0] / np.linalg.norm(led[0])
    right_dir = (rig.right_center - led[0]) / np.linalg.norm(rig.right_center - led[0])
    half = np.radians(70.0)
    # rotate the direction to the right camera away from the left camera's until only it is
    # inside the cone: normal at 68° from the right camera's direction, on the far side
    axis = np.cross(right_dir, left_dir)
    axis /= np.linalg.norm(axis)
    theta = -(half - np.radians(2.0))
    n = right_dir * np.cos(theta) + np.cross(axis, right_dir) * np.sin(theta)
    assert np.degrees(np.arccos(n @ left_dir)) > 70.0
    pts = cam.render_points(led, n[None])
    assert pts.visible_right[0] and not pts.visible_left[0]
    frame = cam.render(led, n[None])
    assert frame.left.max() < 30 and frame.right.max() > 60


def test_occlusion_per_camera(rig):
    cam = SimulatedStereoCamera(rig, SimCameraConfig(read_noise=0.0, shot_noise=False))
    leds = np.array([[-0.03, 0.0, 0.5], [0.03, 0.0, 0.5]])
    normals = np.tile(TOWARD, (2, 1))
    full = detect_blobs_pair(*_pair(cam.render(leds, normals)))
    assert [b.count for b in full] == [2, 2]
    both = detect_blobs_pair(*_pair(cam.render(leds, normals, occluded=[True, False])))
    assert [b.count for b in both] == [1, 1]
    only_left = detect_blobs_pair(
        *_pair(cam.render(leds, normals, occluded=[[True, False], [False, False]]))
    )
    assert [b.count for b in only_left] == [1, 2]


def _pair(frame):
    return frame.left, frame.right


def test_spot_size_follows_distance(rig):
    cam = SimulatedStereoCamera(rig)
    z = np.array([0.25, 0.4, 0.6, 0.8, 1.0])
    leds = np.c_[np.linspace(-0.1, 0.1, 5), np.zeros(5), z]
    pts = cam.render_points(leds, np.tile(TOWARD, (5, 1)))
    assert np.all(np.diff(pts.sigma_left) < 0)
    assert 1.0 <= pts.sigma_left.min() and pts.sigma_left.max() <= 3.0
    cfg = cam.config
    expected = np.sqrt(cfg.optics_sigma_px**2 + (rig.left.fx * cfg.led_radius_m / z) ** 2)
    np.testing.assert_allclose(pts.sigma_left, expected)
    # measured on unsaturated noise-free spots: second moment ≈ σ² (+ pixel 1/12)
    dim = SimulatedStereoCamera(
        rig, SimCameraConfig(read_noise=0.0, shot_noise=False, led_flux_1m=400.0)
    )
    for zi, sig in zip(z[1:4], pts.sigma_left[1:4]):
        led = np.array([[0.0, 0.0, zi]])
        img = dim.render(led, TOWARD[None]).left.astype(float) - dim.config.background
        img = np.clip(img, 0, None)
        xx = np.mgrid[0:480, 0:640][1]
        w = img / img.sum()
        mx = (w * xx).sum()
        var = (w * (xx - mx) ** 2).sum()
        assert np.sqrt(var) == pytest.approx(np.sqrt(sig**2 + 1 / 12), rel=0.08)


def test_saturation_and_sensor_noise(rig):
    cam = SimulatedStereoCamera(rig, seed=2)
    frame = cam.render([[0.0, 0.0, 0.3]], [TOWARD])
    assert frame.left.max() == 255  # a close LED saturates
    bg = frame.left[:100, :100].astype(float)
    assert bg.mean() == pytest.approx(cam.config.background, abs=0.1)
    assert bg.std() == pytest.approx(cam.config.read_noise, rel=0.1)
    quiet = SimulatedStereoCamera(rig, SimCameraConfig(read_noise=0.0, shot_noise=False))
    f = quiet.render(np.zeros((0, 3)))
    assert (f.left == 8).all() and (f.right == 8).all()
    # shot noise: the same LED twice gives different spot pixels only with noise on
    shot = SimulatedStereoCamera(rig, SimCameraConfig(read_noise=0.0, shot_noise=True), seed=1)
    led = [[0.0, 0.0, 0.9]]
    a, b = shot.render(led, [TOWARD]).left, shot.render(led, [TOWARD]).left
    assert not np.array_equal(a, b)
    assert (a[:100, :100] == 8).all()


def test_stray_reflections(rig):
    cam = SimulatedStereoCamera(rig, seed=3)
    counts, elong = [], []
    for _ in range(6):
        frame = cam.render(np.zeros((0, 3)), stray=4)
        n, _ = cv2.connectedComponents((frame.left > 30).astype(np.uint8))
        counts.append(n - 1)
        every = detect_blobs(frame.left, BlobConfig(max_elongation=100.0, reject_border=False))
        default = detect_blobs(frame.left, BlobConfig(reject_border=False))
        # the shape filter keeps exactly the round-enough ones
        assert default.count == int((every.elongation <= 3.0).sum())
        elong.extend(every.elongation)
    assert 20 <= sum(counts) <= 24  # 4 per image, a few may merge
    assert max(elong) > 2.0 and min(elong) < 1.3  # streaks and round spots


def test_reflective_3d_points_triangulate(rig):
    cam = SimulatedStereoCamera(rig, seed=4)
    ghost = np.array([[0.02, -0.03, 0.6]])
    frame = cam.render(np.zeros((0, 3)), stray_points_cam=ghost)
    sp = match_and_triangulate(rig, *detect_blobs_pair(frame.left, frame.right))
    assert sp.count == 1
    np.testing.assert_allclose(sp.points[0], ghost[0], atol=5e-4)


def test_render_points_agree_with_render(rig):
    cam = SimulatedStereoCamera(rig, SimCameraConfig(read_noise=0.0, shot_noise=False))
    leds = np.array([[0.0, 0.0, 0.5], [0.3, 0.0, 0.5], [0.0, 0.0, -0.5], [-0.05, 0.02, 0.6]])
    normals = np.array([TOWARD, TOWARD, TOWARD, -TOWARD])
    pts = cam.render_points(leds, normals)
    # in view / out of the left image / behind / facing away
    np.testing.assert_array_equal(pts.visible_left, [True, False, False, False])
    assert np.isnan(pts.left_px[1:]).all()
    blobs = detect_blobs(cam.render(leds, normals).left)
    assert blobs.count == 1
    np.testing.assert_allclose(blobs.centroids[0], pts.left_px[0], atol=0.05)


def test_simulated_source(rig):
    cam = SimulatedStereoCamera(rig, seed=5)

    def scene(t):
        return np.array([[0.01 * t, 0.0, 0.5]]), np.array([TOWARD]), None

    with SimulatedSource(cam, scene, n_frames=4, fps=50.0) as src:
        frames = list(src)
    assert [f.index for f in frames] == [0, 1, 2, 3]
    np.testing.assert_allclose([f.timestamp for f in frames], [0.0, 0.02, 0.04, 0.06])
    with pytest.raises(InputError, match=r"n_frames: got -1"):
        SimulatedSource(cam, scene, n_frames=-1)
    with pytest.raises(InputError, match=r"fps: got 0"):
        SimulatedSource(cam, scene, n_frames=1, fps=0.0)


def test_chessboard_corners_where_projected(rig):
    cam = SimulatedStereoCamera(rig, seed=6)
    poses = chessboard_poses(rig, 9, 6, 0.02, 2, seed=6)
    obj = np.array([[i * 0.02, j * 0.02, 0.0] for j in range(6) for i in range(9)])
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
    for T in poses:
        frame = cam.render_chessboard(T, 9, 6, 0.02)
        truth = rig.project(obj @ T[:3, :3].T + T[:3, 3])
        for img, px in zip((frame.left, frame.right), truth):
            found, corners = cv2.findChessboardCorners(img, (9, 6))
            assert found
            corners = cv2.cornerSubPix(img, corners, (5, 5), (-1, -1), crit).reshape(-1, 2)
            if np.linalg.norm(corners[0] - px[0]) > np.linalg.norm(corners[-1] - px[0]):
                corners = corners[::-1]
            err = np.linalg.norm(corners - px, axis=1)
            assert np.sqrt(np.mean(err**2)) < 0.1 and err.max() < 0.25


def test_bad_inputs(rig):
    cam = SimulatedStereoCamera(rig)
    with pytest.raises(ShapeError, match=r"leds_cam: got shape \(2, 2\)"):
        cam.render(np.zeros((2, 2)))
    with pytest.raises(
        ShapeError, match=r"normals_cam: got shape \(1, 3\), expected one normal per LED"
    ):
        cam.render(np.zeros((2, 3)) + 0.5, np.zeros((1, 3)))
    with pytest.raises(InputError, match=r"normals_cam: got a zero vector"):
        cam.render([[0.0, 0.0, 0.5]], [[0.0, 0.0, 0.0]])
    with pytest.raises(ShapeError, match=r"occluded: got shape \(3,\), expected \(1,\) bools"):
        cam.render([[0.0, 0.0, 0.5]], occluded=[True, False, True])
    with pytest.raises(InputError, match=r"stray: got -1, expected an integer ≥ 0"):
        cam.render([[0.0, 0.0, 0.5]], stray=-1)
    with pytest.raises(InputError, match=r"rig: got str"):
        SimulatedStereoCamera("rig")
    with pytest.raises(InputError, match=r"read_noise: got -1"):
        SimCameraConfig(read_noise=-1.0)
    with pytest.raises(InputError, match=r"led_flux_1m: got 0"):
        SimCameraConfig(led_flux_1m=0.0)
    with pytest.raises(InputError, match=r"emission_half_angle_deg: got 200"):
        SimCameraConfig(emission_half_angle_deg=200.0)
    with pytest.raises(InputError, match=r"cols: got 1, expected an integer ≥ 2"):
        cam.render_chessboard(np.eye(4), 1, 6, 0.02)
    with pytest.raises(InputError, match=r"square: got 20"):
        cam.render_chessboard(np.eye(4), 9, 6, 20.0)
    with pytest.raises(TransformError, match=r"T_cam_board"):
        cam.render_chessboard(np.eye(4) * 2.0, 9, 6, 0.02)
    with pytest.raises(InputError, match=r"depth: got \(0.05, 0.08\)"):
        chessboard_poses(rig, 9, 6, 0.02, 3, depth=(0.05, 0.08))
