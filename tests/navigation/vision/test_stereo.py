"""Triangulation accuracy and epipolar matching with strays and occlusion."""

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from navigation.sim.camera import SimulatedStereoCamera
from navigation.vision.blobs import detect_blobs_pair
from navigation.vision.camera import StereoRig, bumblebee2
from navigation.vision.stereo import StereoPoints, match_and_triangulate, triangulate
from planning.errors import GeometryError, InputError, ShapeError

# 5-LED planar patterns on a 20 mm grid (T, L and "Seven"-like), marker frame [m]
PATTERNS = [
    np.array([[0, 0], [20, 0], [40, 0], [20, 20], [20, 40]]),
    np.array([[0, 0], [0, 20], [0, 40], [20, 40], [40, 40]]),
    np.array([[0, 0], [20, 0], [40, 0], [40, 20], [20, 40]]),
]


@pytest.fixture(scope="module")
def rig():
    return bumblebee2()


def marker_scene(rng, rig, z=(0.3, 0.8), n_markers=3):
    """LED positions and normals [m, cam] of markers facing the rig, apart in both images."""
    leds, normals = [], []
    centres, seen = [], []
    while len(centres) < n_markers:
        zc = rng.uniform(*z)
        c = np.array([rng.uniform(-0.15, 0.1) * zc / 0.5, rng.uniform(-0.1, 0.1) * zc / 0.5, zc])
        pl, pr = rig.project(c)
        if any(min(np.linalg.norm(pl - a), np.linalg.norm(pr - b)) < 90 for a, b in seen):
            continue
        centres.append(c)
        seen.append((pl, pr))
    for k, c in enumerate(centres):
        # facing the camera (marker +z towards -z of cam), random tilt ≤ 40°, any roll
        R = (
            Rotation.from_rotvec(rng.normal(0, 0.35, 3))
            * Rotation.from_euler("z", rng.uniform(0, 2 * np.pi))
        ).as_matrix() @ np.diag([1.0, -1.0, -1.0])
        p = np.c_[PATTERNS[k % 3] / 1000.0, np.zeros(5)]
        leds.append((p - p.mean(0)) @ R.T + c)
        normals.append(np.tile(R[:, 2], (5, 1)))
    return np.vstack(leds), np.vstack(normals)


def test_triangulate_exact_points(rig):
    rng = np.random.default_rng(0)
    z = rng.uniform(0.3, 1.5, 300)
    pts = np.c_[rng.uniform(-0.25, 0.25, 300) * z, rng.uniform(-0.18, 0.18, 300) * z, z]
    left, right = rig.project(pts)
    sp = triangulate(rig, left, right)
    assert isinstance(sp, StereoPoints)
    np.testing.assert_allclose(sp.points, pts, atol=1e-7)
    assert sp.reproj_error_px.max() < 1e-6
    np.testing.assert_array_equal(sp.left_index, np.arange(300))


def test_triangulate_agrees_with_opencv(rig):
    """Same points as cv2.undistortPoints + cv2.triangulatePoints (DLT) on noisy centroids."""
    rng = np.random.default_rng(1)
    z = rng.uniform(0.3, 0.8, 200)
    pts = np.c_[rng.uniform(-0.2, 0.2, 200) * z, rng.uniform(-0.15, 0.15, 200) * z, z]
    left, right = rig.project(pts)
    left += rng.normal(0, 0.1, left.shape)
    right += rng.normal(0, 0.1, right.shape)
    ideal_l = rig.left.undistort_pixels(left)
    ideal_r = rig.right.undistort_pixels(right)
    X = cv2.triangulatePoints(rig.P_left, rig.P_right, ideal_l.T, ideal_r.T)
    ref = (X[:3] / X[3]).T
    mine = triangulate(rig, left, right).points
    assert np.abs(mine - ref).max() < 2e-5  # 0.02 mm: two estimators, same data


@pytest.mark.parametrize("z", [0.5, 0.8])
def test_depth_noise_follows_z2_over_fb(rig, z):
    """δZ = Z² δd / (f B): ≈ 0.26 mm per 0.1 px of disparity error at 500 mm."""
    rng = np.random.default_rng(2)
    n = 4000
    pts = np.c_[rng.uniform(-0.05, 0.05, n), rng.uniform(-0.05, 0.05, n), np.full(n, z)]
    left, right = rig.project(pts)
    f, B = rig.rectification.f, rig.baseline
    # (a) 0.1 px of disparity error only
    noisy = left.copy()
    noisy[:, 0] += rng.normal(0, 0.1, n)
    dz = triangulate(rig, noisy, right).points[:, 2] - pts[:, 2]
    predicted = z**2 * 0.1 / (f * B)
    if z == 0.5:
        assert predicted == pytest.approx(0.257e-3, rel=0.01)
    assert np.std(dz) == pytest.approx(predicted, rel=0.06)
    # (b) 0.1 px isotropic noise on every centroid: δd = 0.1·√2 px
    sigma = 0.1
    nl = left + rng.normal(0, sigma, left.shape)
    nr = right + rng.normal(0, sigma, right.shape)
    sp = triangulate(rig, nl, nr)
    dz = sp.points[:, 2] - pts[:, 2]
    assert np.std(dz) == pytest.approx(z**2 * sigma * np.sqrt(2) / (f * B), rel=0.06)
    assert abs(np.mean(dz)) < 3 * np.std(dz) / np.sqrt(n) + 2e-6
    # reprojection error |Δy| / 2 with Δy ~ N(0, 2σ²): mean σ / √π
    assert np.mean(sp.reproj_error_px) == pytest.approx(sigma / np.sqrt(np.pi), rel=0.06)


def test_triangulate_refuses(rig):
    with pytest.raises(
        ShapeError, match=r"px_right: got shape \(2, 2\), expected the shape of px_left \(3, 2\)"
    ):
        triangulate(rig, np.zeros((3, 2)) + 300, np.zeros((2, 2)) + 300)
    with pytest.raises(
        GeometryError, match=r"px_right: got pair\(s\) \[0\] with non-positive disparity"
    ):
        triangulate(rig, [[300.0, 240.0]], [[320.0, 240.0]])
    with pytest.raises(ShapeError, match=r"px_left: .*finite"):
        triangulate(rig, [[np.nan, 240.0]], [[320.0, 240.0]])
    assert triangulate(rig, np.zeros((0, 2)), np.zeros((0, 2))).count == 0


def test_matching_with_strays_and_occlusion(rig):
    """Random marker scenes, 0.1 px noise, 3 strays per image, hidden LEDs per camera."""
    rng = np.random.default_rng(3)
    tol = 1.5
    n_true = n_found = n_wrong = n_stray_pairs = 0
    for _ in range(300):
        leds, _ = marker_scene(rng, rig)
        left, right = rig.project(leds)
        left += rng.normal(0, 0.1, left.shape)
        right += rng.normal(0, 0.1, right.shape)
        keep_l = np.ones(len(leds), bool)
        keep_r = np.ones(len(leds), bool)
        keep_l[rng.choice(len(leds), 1)] = False  # hidden from the left camera
        keep_r[rng.choice(len(leds), 1)] = False  # hidden from the right camera
        strays_l = rng.uniform([5, 5], [635, 475], (3, 2))
        strays_r = rng.uniform([5, 5], [635, 475], (3, 2))
        pl = np.vstack([left[keep_l], strays_l])
        pr = np.vstack([right[keep_r], strays_r])
        # shuffle so that order carries no information
        perm_l = rng.permutation(len(pl))
        perm_r = rng.permutation(len(pr))
        id_l = np.r_[np.flatnonzero(keep_l), -1 - np.arange(3)][perm_l]
        id_r = np.r_[np.flatnonzero(keep_r), -1 - np.arange(3)][perm_r]
        sp = match_and_triangulate(rig, pl[perm_l], pr[perm_r], epipolar_tol_px=tol)
        both = keep_l & keep_r
        n_true += both.sum()
        a, b = id_l[sp.left_index], id_r[sp.right_index]
        good = (a == b) & (a >= 0)
        n_found += good.sum()
        n_wrong += ((a != b) & (a >= 0) & (b >= 0)).sum()
        n_stray_pairs += ((a < 0) | (b < 0)).sum()
        # every accepted pair obeys the epipolar tolerance and the depth range
        assert (2 * sp.reproj_error_px <= tol + 1e-9).all()
        assert ((sp.points[:, 2] > 0.1) & (sp.points[:, 2] < 2.6)).all()
        np.testing.assert_allclose(sp.points[good], leds[a[good]], atol=0.004)
        assert len(set(sp.left_index)) == len(sp.left_index)
        assert len(set(sp.right_index)) == len(sp.right_index)
    assert n_found / n_true >= 0.99
    assert n_wrong / n_true <= 0.005
    assert n_stray_pairs / 300 < 0.5  # a stray pairs only when it falls on an epipolar line


def test_same_row_leds_keep_their_order(rig):
    """Five LEDs on one image row (a marker bar seen square-on): the epipolar cost is the
    same for every pairing, the continuity term orders them correctly."""
    rng = np.random.default_rng(4)
    for _ in range(50):
        z = rng.uniform(0.3, 0.8)
        x0 = rng.uniform(-0.1, 0.0)
        leds = np.c_[x0 + np.arange(5) * 0.02, np.zeros(5), z + rng.normal(0, 0.002, 5)]
        leds = np.vstack([leds, [x0 + 0.04, 0.04, z]])  # one LED off the row
        left, right = rig.project(leds)
        left += rng.normal(0, 0.1, left.shape)
        right += rng.normal(0, 0.1, right.shape)
        perm = rng.permutation(6)
        sp = match_and_triangulate(rig, left, right[perm])
        assert sp.count == 6
        np.testing.assert_array_equal(perm[sp.right_index], sp.left_index)


def test_depth_range_and_tolerance(rig):
    leds = np.array([[0.0, 0.0, 0.5], [0.05, 0.02, 0.6]])
    left, right = rig.project(leds)
    # a right-image stray on the first LED's row at a disparity meaning Z ≈ 4 m
    shift = rig.rectification.f * 0.12 * (1 / 0.5 - 1 / 4.0)
    fake = right[:1] + np.array([shift, 0.0])
    sp = match_and_triangulate(rig, left[:1], fake)
    assert sp.count == 0
    sp = match_and_triangulate(rig, left[:1], fake, depth_range=(0.2, 5.0))
    assert sp.count == 1 and 3.5 < sp.points[0, 2] < 4.5
    # 2 px off the epipolar line: rejected at 1.5 px, accepted at 3 px
    off = right + np.array([0.0, 2.0])
    assert match_and_triangulate(rig, left, off).count == 0
    assert match_and_triangulate(rig, left, off, epipolar_tol_px=3.0).count == 2
    assert match_and_triangulate(rig, left, np.zeros((0, 2))).count == 0
    with pytest.raises(InputError, match=r"epipolar_tol_px: got 0"):
        match_and_triangulate(rig, left, right, epipolar_tol_px=0.0)
    with pytest.raises(InputError, match=r"epipolar_sigma_px: got -1"):
        match_and_triangulate(rig, left, right, epipolar_sigma_px=-1.0)
    with pytest.raises(InputError, match=r"depth_range: got \(1.0, 0.5\)"):
        match_and_triangulate(rig, left, right, depth_range=(1.0, 0.5))
    with pytest.raises(ShapeError, match=r"right: got shape \(2, 3\)"):
        match_and_triangulate(rig, left, np.zeros((2, 3)))


def test_image_pipeline_three_markers_three_strays(rig):
    """Rendered images → blobs → matching: every LED seen by both cameras is triangulated."""
    rng = np.random.default_rng(5)
    cam = SimulatedStereoCamera(rig, seed=5)
    errors = []
    for _ in range(10):
        leds, normals = marker_scene(rng, rig, z=(0.4, 0.7))
        frame = cam.render(leds, normals, stray=3)
        truth = cam.render_points(leds, normals)
        left, right = detect_blobs_pair(frame.left, frame.right)
        sp = match_and_triangulate(rig, left, right)
        d = np.linalg.norm(sp.points[:, None, :] - leds[None], axis=2)
        close = d.min(axis=0) < 0.002
        seen = truth.visible_left & truth.visible_right
        assert close[seen].mean() >= 0.9  # overlapping spots/strays may take one or two
        errors.append(d.min(axis=0)[seen & close])
    err = np.concatenate(errors)
    assert np.sqrt(np.mean(err**2)) < 0.3e-3  # [m]


def test_vertical_rig(rig):
    """A rig with the second camera below the first: disparity along the columns."""
    vertical = StereoRig(rig.left, rig.left, np.eye(3), [0.0, -0.1, 0.0])
    assert vertical.rectification.axis == 1
    rng = np.random.default_rng(6)
    z = rng.uniform(0.3, 1.0, 50)
    pts = np.c_[rng.uniform(-0.2, 0.2, 50) * z, rng.uniform(-0.1, 0.1, 50) * z, z]
    left, right = vertical.project(pts)
    np.testing.assert_allclose(triangulate(vertical, left, right).points, pts, atol=1e-7)
    perm = rng.permutation(50)
    sp = match_and_triangulate(vertical, left, right[perm])
    assert sp.count >= 48
    good = perm[sp.right_index] == sp.left_index
    # random points (no depth coherence): the few wrong pairs are true ambiguities, two
    # points on one epipolar line within the noise
    assert good.mean() >= 0.9
    np.testing.assert_allclose(sp.points[good], pts[sp.left_index[good]], atol=1e-7)
    bad = ~good
    cols = vertical.rectify_pixels(left, "left")[:, 0]
    for i, j in zip(sp.left_index[bad], perm[sp.right_index[bad]]):
        assert abs(cols[i] - cols[j]) < 1.0
