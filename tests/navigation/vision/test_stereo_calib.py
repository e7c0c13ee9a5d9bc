"""Stereo calibration: simulated chessboard pairs recover the known rig; real photos
(OpenCV's sample pairs, tests/data/stereo_chessboard_opencv) agree with a direct
``cv2.stereoCalibrate``."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from navigation.markers.rigid import rigid_fit
from navigation.sim.camera import SimulatedStereoCamera, chessboard_poses
from navigation.vision.camera import bumblebee2
from navigation.vision.frames import read_gray
from navigation.vision.stereo import triangulate
from navigation.vision.stereo_calib import (
    Chessboard,
    _canonical,
    _orders,
    _orient_pair,
    calibrate_stereo,
    calibrate_stereo_dir,
    find_board,
)
from planning.errors import CalibrationError, FileAccessError, InputError, ShapeError

BOARD = Chessboard(9, 6, 0.020)


@pytest.fixture(scope="module")
def rig():
    return bumblebee2()


@pytest.fixture(scope="module")
def poses(rig):
    return chessboard_poses(rig, BOARD.cols, BOARD.rows, BOARD.square, 13, seed=11)


@pytest.fixture(scope="module")
def frames(rig, poses):
    cam = SimulatedStereoCamera(rig, seed=11)
    return [cam.render_chessboard(T, BOARD.cols, BOARD.rows, BOARD.square) for T in poses]


@pytest.fixture(scope="module")
def result(frames):
    return calibrate_stereo(frames, BOARD)


def test_recovers_the_rig(rig, result):
    got = result.rig
    assert abs(got.baseline - rig.baseline) < 0.5e-3  # baseline within 0.5 mm
    np.testing.assert_allclose(got.T, rig.T, atol=1e-3)
    for a, b in ((got.left, rig.left), (got.right, rig.right)):
        assert a.fx == pytest.approx(b.fx, rel=0.005)  # focal length within 0.5 %
        assert a.fy == pytest.approx(b.fy, rel=0.005)
        np.testing.assert_allclose(a.K[:2, 2], b.K[:2, 2], atol=3.0)
    angle = np.degrees(np.arccos(np.clip((np.trace(got.R @ rig.R.T) - 1) / 2, -1, 1)))
    assert angle < 0.1  # [deg]
    # what the tracker needs: true image points triangulated with the calibrated rig give
    # the true geometry (up to the cam frame's small gauge freedom) to a fraction of a mm
    rng = np.random.default_rng(0)
    z = rng.uniform(0.4, 0.7, 60)
    pts = np.c_[rng.uniform(-0.15, 0.15, 60) * z / 0.5, rng.uniform(-0.1, 0.1, 60) * z / 0.5, z]
    rec = triangulate(got, *rig.project(pts)).points
    fit = rigid_fit(pts, rec)
    assert fit.rms < 0.2e-3
    d_true = np.linalg.norm(pts[1:] - pts[0], axis=1)
    d_rec = np.linalg.norm(rec[1:] - rec[0], axis=1)
    assert np.abs(d_rec / d_true - 1).max() < 2e-3


def test_quality_figures(result, frames):
    assert result.rms_px < 0.3
    assert result.verdict == "good"
    assert result.rms_left_px < 0.3 and result.rms_right_px < 0.3
    assert result.per_view_errors_px.shape == (len(frames), 2)
    assert np.all(result.per_view_errors_px < 0.5)
    assert result.pairs_used == tuple(str(i) for i in range(len(frames)))
    assert result.pairs_rejected == ()


def test_too_few_pairs(frames):
    blank = np.full_like(frames[0].left, 70)
    pairs = [(f.left, f.right) for f in frames[:5]] + [(blank, blank)] * 3
    with pytest.raises(
        CalibrationError, match=r"found in both images of 5 of 8 pairs; need at least 8"
    ):
        calibrate_stereo(pairs, BOARD)
    # one camera missing the board is as bad as both
    pairs = [(f.left, blank) for f in frames[:9]]
    with pytest.raises(CalibrationError, match=r"of 0 of 9 pairs"):
        calibrate_stereo(pairs, BOARD)


def test_rejected_pairs_are_reported(frames):
    blank = np.full_like(frames[0].left, 70)
    pairs = [(f.left, f.right) for f in frames[:8]] + [(blank, frames[8].right)]
    names = [f"{i:03d}" for i in range(9)]
    res = calibrate_stereo(pairs, BOARD, names=names)
    assert res.pairs_rejected == ("008",)
    assert len(res.pairs_used) == 8


def test_corner_order_is_canonical(frames, rig, poses):
    f = frames[0]
    cl = find_board(f.left, BOARD)
    cr = find_board(f.right, BOARD)
    a, b = _orient_pair(cl, cr, BOARD)
    # whatever order the detector returns in either image, the pair comes out the same
    for left in _orders(cl, BOARD)[:2]:  # the left image: as found or turned by 180°
        for right in _orders(cr, BOARD):  # the right: any of the grid's four orders
            a2, b2 = _orient_pair(left, right, BOARD)
            np.testing.assert_array_equal(a2, a)
            np.testing.assert_array_equal(b2, b)
    # rows of corners run left to right in both images; corner k is one physical corner
    for c in (a, b):
        assert np.diff(c.reshape(6, 9, 2), axis=1)[..., 0].mean() > 0
    np.testing.assert_array_equal(_canonical(a[::-1].copy(), BOARD), a)
    obj = BOARD.object_points().astype(np.float64)
    true_l, true_r = rig.project(obj @ poses[0][:3, :3].T + poses[0][:3, 3])
    order = np.argmin(np.linalg.norm(true_l[None] - a[:, None], axis=2), axis=1)
    assert np.linalg.norm(true_r[order] - b, axis=1).max() < 0.5  # [px]
    # symmetric board (cols + rows even): the right view follows the left one
    even = Chessboard(8, 6, 0.02)
    pts = np.random.default_rng(0).uniform(0, 100, (48, 2)).astype(np.float32)
    left, right = _orient_pair(pts, pts[::-1].copy(), even)
    np.testing.assert_array_equal(right, left)


def _glare(image, at, sigma_px):
    """``image`` with a saturating highlight of ``sigma_px`` centred at pixel ``at``."""
    ys, xs = np.mgrid[0 : image.shape[0], 0 : image.shape[1]]
    spot = 400.0 * np.exp(-((xs - at[0]) ** 2 + (ys - at[1]) ** 2) / (2 * sigma_px**2))
    return np.clip(image + spot, 0, 255).astype(np.uint8)


def test_corner_order_ignores_lighting(frames):
    """Glare on the dark outer square next to a board corner: it now looks white."""
    for f in frames[:4]:
        plain = _orient_pair(find_board(f.left, BOARD), find_board(f.right, BOARD), BOARD)
        g = plain[1].reshape(6, 9, 2)
        ends = [(g[0, 0], g[0, 1], g[1, 0]), (g[-1, -1], g[-1, -2], g[-2, -1])]
        outside = [p0 - 0.5 * (pa - p0) - 0.5 * (pb - p0) for p0, pa, pb in ends]
        dark = min(outside, key=lambda q: f.right[int(q[1]), int(q[0])])
        spacing = float(np.linalg.norm(g[0, 1] - g[0, 0]))
        right = _glare(f.right, dark, 0.3 * spacing)
        assert right[int(dark[1]), int(dark[0])] == 255  # the dark square is now the brightest
        glare = _orient_pair(find_board(f.left, BOARD), find_board(right, BOARD), BOARD)
        np.testing.assert_array_equal(glare[0], plain[0])
        # same order: each corner where it was (the one beside the highlight moves by up
        # to half a pixel); a wrong order would put corners a square (≥ 20 px) away
        np.testing.assert_allclose(glare[1], plain[1], atol=1.0)  # [px]


def test_bad_inputs(frames, tmp_path):
    with pytest.raises(InputError, match=r"cols: got 2, expected an integer ≥ 3"):
        Chessboard(2, 6, 0.02)
    with pytest.raises(InputError, match=r"board: got 6x6, expected cols ≠ rows"):
        Chessboard(6, 6, 0.02)
    with pytest.raises(InputError, match=r"square: got 20, expected a square side of 1–500 mm"):
        Chessboard(9, 6, 20.0)
    assert find_board(np.zeros((480, 640), np.uint8), BOARD) is None
    with pytest.raises(ShapeError, match=r"image: .*expected a 2-D uint8 image"):
        find_board(np.zeros((480, 640), np.float32), BOARD)
    small = np.zeros((240, 320), np.uint8)
    with pytest.raises(
        ShapeError, match=r"left: got size \(320, 240\), expected size \(640, 480\)"
    ):
        calibrate_stereo([(frames[0].left, frames[0].right), (small, small)], BOARD)
    with pytest.raises(ShapeError, match=r"right: .*2-D uint8"):
        calibrate_stereo([(frames[0].left, frames[0].right.astype(float))], BOARD)
    with pytest.raises(InputError, match=r"names: got 1 names, expected one per pair \(2\)"):
        calibrate_stereo(frames[:2], BOARD, names=["a"])
    with pytest.raises(InputError, match=r"min_pairs: got 2"):
        calibrate_stereo(frames[:2], BOARD, min_pairs=2)
    with pytest.raises(
        CalibrationError, match=r"no left_NNN.png/right_NNN.png \(or leftNN.jpg/rightNN.jpg\) pairs"
    ):
        calibrate_stereo_dir(tmp_path, BOARD)
    with pytest.raises(FileAccessError, match=r"images: got .*nope"):
        calibrate_stereo_dir(tmp_path / "nope", BOARD)


# -- real photographs -------------------------------------------------------------------

PHOTOS = Path(__file__).resolve().parents[2] / "data" / "stereo_chessboard_opencv"
PHOTO_NAMES = ("01", "02", "03", "04", "05", "06", "07", "08", "09", "11", "12", "13", "14")
#: The photographed board: 9×6 inner corners; its square side is not documented, 25 mm
#: is nominal (the baseline scales with it, the focal lengths do not).
PHOTO_BOARD = Chessboard(9, 6, 0.025)


@pytest.fixture(scope="module")
def photos():
    return [
        tuple(read_gray(PHOTOS / f"{side}{n}.jpg", field=side) for side in ("left", "right"))
        for n in PHOTO_NAMES
    ]


def _direct_cv2(pairs, board):
    """The lean OpenCV recipe, as its documentation gives it, on the same model (k3 = 0)."""
    pattern = board.pattern_size
    subpix = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)
    found = {"left": [], "right": []}
    for left, right in pairs:
        for side, img in (("left", left), ("right", right)):
            ok, corners = cv2.findChessboardCorners(img, pattern)
            assert ok
            found[side].append(cv2.cornerSubPix(img, corners, (11, 11), (-1, -1), subpix))
    obj = [board.object_points().reshape(-1, 1, 3)] * len(pairs)
    size = pairs[0][0].shape[::-1]
    flags = cv2.CALIB_FIX_K3
    _, K1, D1, _, _ = cv2.calibrateCamera(obj, found["left"], size, None, None, flags=flags)
    _, K2, D2, _, _ = cv2.calibrateCamera(obj, found["right"], size, None, None, flags=flags)
    rms, K1, _, K2, _, _, T, _, _ = cv2.stereoCalibrate(
        obj, found["left"], found["right"], K1, D1, K2, D2, size,
        flags=flags | cv2.CALIB_USE_INTRINSIC_GUESS,
    )  # fmt: skip
    return rms, K1, K2, T.ravel()


def test_real_photos_with_glare(photos):
    """All 13 pairs are used; pairs 08 and 12 have glare that once flipped their order."""
    res = calibrate_stereo(photos, PHOTO_BOARD, names=list(PHOTO_NAMES))
    assert res.pairs_used == PHOTO_NAMES and res.pairs_rejected == ()
    assert res.rms_px < 0.6  # 0.442 px here; 36 px when the right order of 08, 12 flipped
    assert np.all(res.per_view_errors_px < 1.5)  # pair 02 is the worst, 1.23 px
    rms, K1, K2, T = _direct_cv2(photos, PHOTO_BOARD)
    assert res.rms_px == pytest.approx(rms, abs=0.02)
    # other sub-pixel windows and stopping rules, the same model: 0.003–0.04 % apart here
    rig = res.rig
    for got, ref in ((rig.left, K1), (rig.right, K2)):
        assert got.fx == pytest.approx(ref[0, 0], rel=1e-3)
        assert got.fy == pytest.approx(ref[1, 1], rel=1e-3)
        np.testing.assert_allclose(got.K[:2, 2], ref[:2, 2], atol=1.0)  # [px]
    assert rig.baseline == pytest.approx(np.linalg.norm(T), rel=1e-3)
