"""Pinhole camera, stereo rig and the default Bumblebee2 rig."""

import cv2
import numpy as np
import pytest

from navigation.vision.camera import PinholeCamera, StereoRig, bumblebee2
from planning.errors import GeometryError, InputError, ShapeError


@pytest.fixture(scope="module")
def rig():
    return bumblebee2()


def random_points(n, seed=0, z=(0.3, 1.0)):
    rng = np.random.default_rng(seed)
    Z = rng.uniform(*z, n)
    return np.stack([rng.uniform(-0.3, 0.3, n) * Z, rng.uniform(-0.22, 0.22, n) * Z, Z], 1)


def test_bumblebee2_numbers(rig):
    f = 6.0 / 0.0074
    assert rig.left.fx == pytest.approx(f, abs=1e-9)
    assert rig.left.fy == pytest.approx(f, abs=1e-9)
    assert 810.0 < f < 811.5
    assert tuple(rig.left.K[:2, 2]) == (319.5, 239.5)
    assert rig.left.image_size == rig.right.image_size == (640, 480)
    assert rig.baseline == pytest.approx(0.120, abs=1e-12)
    np.testing.assert_allclose(rig.T, [-0.12, 0.0, 0.0])
    # right camera to the +x of the left one, small residual rotation (~0.1°)
    assert rig.right_center[0] == pytest.approx(0.12, abs=1e-4)
    angle = np.degrees(np.arccos((np.trace(rig.R) - 1) / 2))
    assert 0.05 < angle < 0.2


def test_project_matches_opencv(rig):
    pts = random_points(200)
    for cam, R, T in ((rig.left, np.eye(3), np.zeros(3)), (rig.right, rig.R, rig.T)):
        ref, _ = cv2.projectPoints(pts, cv2.Rodrigues(R)[0], T, cam.K, cam.dist)
        mine = cam.project(pts @ R.T + T)
        np.testing.assert_allclose(mine, ref.reshape(-1, 2), atol=1e-9)
    left, right = rig.project(pts)
    np.testing.assert_allclose(left, rig.left.project(pts))
    np.testing.assert_allclose(right, rig.right.project(pts @ rig.R.T + rig.T))


def test_undistort_inverts_distortion_up_to_the_corners(rig):
    cam = rig.left
    xs, ys = np.meshgrid(np.linspace(0, 639, 17), np.linspace(0, 479, 13))
    px = np.stack([xs.ravel(), ys.ravel()], 1)
    ideal = cam.undistort_pixels(px)
    # distorting the ideal pixels again gives the input back
    np.testing.assert_allclose(
        cam.normalized_to_pixels((ideal - cam.K[:2, 2]) / cam.fx), px, atol=1e-6
    )
    # ideal pixels of projected points equal K (X/Z, Y/Z)
    pts = random_points(100, seed=1)
    ideal = cam.undistort_pixels(cam.project(pts))
    expected = (pts[:, :2] / pts[:, 2:]) * cam.fx + cam.K[:2, 2]
    np.testing.assert_allclose(ideal, expected, atol=1e-6)


def test_strong_distortion_gets_more_iterations():
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    cam = PinholeCamera(K, np.array([-0.32, 0.12, 0.001, -0.001, -0.02]), (640, 480))
    assert cam.undistort_criteria[1] > 5
    xs, ys = np.meshgrid(np.linspace(0, 639, 9), np.linspace(0, 479, 7))
    px = np.stack([xs.ravel(), ys.ravel()], 1)
    np.testing.assert_allclose(cam.normalized_to_pixels(cam.normalize(px)), px, atol=1e-5)


def test_rays_are_unit_and_through_the_points(rig):
    pts = random_points(50, seed=2)
    rays = rig.left.rays(rig.left.project(pts))
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0)
    np.testing.assert_allclose(rays, pts / np.linalg.norm(pts, axis=1, keepdims=True), atol=1e-9)


def test_projection_matrices_and_fundamental(rig):
    pts = random_points(50, seed=3)
    h = np.c_[pts, np.ones(len(pts))]
    ideal_l = rig.left.undistort_pixels(rig.project(pts)[0])
    ideal_r = rig.right.undistort_pixels(rig.project(pts)[1])
    pl = h @ rig.P_left.T
    pr = h @ rig.P_right.T
    np.testing.assert_allclose(pl[:, :2] / pl[:, 2:], ideal_l, atol=1e-6)
    np.testing.assert_allclose(pr[:, :2] / pr[:, 2:], ideal_r, atol=1e-6)
    F = rig.fundamental
    xl = np.c_[ideal_l, np.ones(len(pts))]
    xr = np.c_[ideal_r, np.ones(len(pts))]
    line = xl @ F.T
    dist = np.abs((xr * line).sum(1)) / np.hypot(line[:, 0], line[:, 1])
    assert dist.max() < 1e-6


def test_rig_transforms(rig):
    np.testing.assert_allclose(rig.T_right_cam @ rig.T_cam_right, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(rig.T_cam_right[:3, 3], rig.right_center)
    p = np.array([0.01, 0.02, 0.5])
    np.testing.assert_allclose((rig.T_right_cam @ np.r_[p, 1])[:3], rig.R @ p + rig.T)


def test_rectified_rows_agree(rig):
    pts = random_points(300, seed=4)
    left, right = rig.project(pts)
    rl = rig.rectify_pixels(left, "left")
    rr = rig.rectify_pixels(right, "right")
    assert rig.rectification.axis == 0
    assert np.abs(rl[:, 1] - rr[:, 1]).max() < 1e-6
    d = rl[:, 0] - rr[:, 0]
    fb = -rig.rectification.P2[0, 3]
    # depth along the rectified axis from the disparity
    z_rect = (pts @ rig.rectification.R1.T)[:, 2]
    np.testing.assert_allclose(fb / d, z_rect, rtol=1e-9)


def test_project_behind_camera(rig):
    pts = np.array([[0.0, 0.0, 0.5], [0.0, 0.0, -0.2]])
    with pytest.raises(GeometryError, match=r"points: got 1 point\(s\) with Z ≤ 0"):
        rig.left.project(pts)
    out = rig.left.project(pts, allow_behind=True)
    assert np.isfinite(out[0]).all() and np.isnan(out[1]).all()
    assert not rig.left.in_image(out)[1]


def K(fx=800.0, fy=800.0, cx=320.0, cy=240.0):
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])


@pytest.mark.parametrize(
    ("kwargs", "error", "pattern"),
    [
        ({"K": K(fx=0.0)}, InputError, r"K: got fx=0.*singular K"),
        ({"K": K(fy=-5.0)}, InputError, r"singular K"),
        ({"K": np.full((3, 3), np.nan)}, ShapeError, r"K: .*finite"),
        ({"K": np.eye(3)[:2]}, ShapeError, r"K: got shape \(2, 3\), expected shape 3×3"),
        (
            {"K": np.array([[800, 0, 320], [0, 800, 240], [0, 1, 1.0]])},
            InputError,
            r"K: .*\[0, 0, 1\]",
        ),
        ({"K": K(cx=900.0)}, InputError, r"principal point .* inside the 640×480 image"),
        ({"dist": np.zeros(3)}, ShapeError, r"dist: got shape \(3,\), expected 4 or 5"),
        ({"dist": np.zeros(8)}, ShapeError, r"dist: .*k1 k2 p1 p2"),
        ({"dist": np.array([0.1, np.nan, 0, 0, 0])}, ShapeError, r"dist: .*finite"),
        ({"image_size": (640,)}, InputError, r"image_size: .*\(width, height\)"),
        ({"image_size": (0, 480)}, InputError, r"image_size"),
        ({"image_size": (640.5, 480)}, InputError, r"image_size"),
        ({"image_size": "640x480"}, InputError, r"image_size"),
    ],
)
def test_camera_validation(kwargs, error, pattern):
    args = {"K": K(), "dist": np.zeros(5), "image_size": (640, 480)} | kwargs
    with pytest.raises(error, match=pattern):
        PinholeCamera(**args)


def test_four_coefficients_accepted():
    cam = PinholeCamera(K(), [0.1, 0.01, 0.0, 0.0], (640, 480))
    assert cam.dist.shape == (5,) and cam.dist[4] == 0.0
    assert not cam.K.flags.writeable


def test_rig_validation(rig):
    cam = rig.left
    with pytest.raises(InputError, match=r"R: .*rotation matrix"):
        StereoRig(cam, cam, np.eye(3) * 2.0, [-0.1, 0, 0])
    with pytest.raises(InputError, match=r"R: .*rotation matrix"):
        StereoRig(cam, cam, np.diag([1.0, 1.0, -1.0]), [-0.1, 0, 0])
    with pytest.raises(InputError, match=r"T: got baseline 0 m, expected a baseline of 1 mm"):
        StereoRig(cam, cam, np.eye(3), [0.0, 0.0, 0.0])
    with pytest.raises(InputError, match=r"T: got baseline 120 m"):
        StereoRig(cam, cam, np.eye(3), [-120.0, 0.0, 0.0])
    with pytest.raises(ShapeError, match=r"T: got shape"):
        StereoRig(cam, cam, np.eye(3), [0.1, 0.0])
    with pytest.raises(InputError, match=r"left: got ndarray, expected PinholeCamera"):
        StereoRig(np.eye(3), cam, np.eye(3), [-0.1, 0, 0])
    with pytest.raises(InputError, match=r"side: got middle"):
        rig.rectify_pixels(np.zeros((1, 2)), "middle")
    with pytest.raises(ShapeError, match=r"points_cam: got shape \(2, 2\)"):
        rig.project(np.zeros((2, 2)))
    with pytest.raises(ShapeError, match=r"px: .*finite"):
        rig.left.normalize(np.array([[np.nan, 1.0]]))
