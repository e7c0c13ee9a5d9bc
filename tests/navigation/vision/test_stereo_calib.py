"""Stereo calibration from simulated chessboard pairs recovers the known rig."""

import numpy as np
import pytest

from navigation.markers.rigid import rigid_fit
from navigation.sim.camera import SimulatedStereoCamera, chessboard_poses
from navigation.vision.camera import bumblebee2
from navigation.vision.stereo import triangulate
from navigation.vision.stereo_calib import (
    Chessboard,
    _canonical,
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
def frames(rig):
    poses = chessboard_poses(rig, BOARD.cols, BOARD.rows, BOARD.square, 13, seed=11)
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


def test_corner_order_is_canonical(frames):
    f = frames[0]
    cl = find_board(f.left, BOARD)
    cr = find_board(f.right, BOARD)
    a, b = _orient_pair(cl, cr, f.left, f.right, BOARD)
    a2, b2 = _orient_pair(cl[::-1].copy(), cr, f.left, f.right, BOARD)
    np.testing.assert_array_equal(a, a2)
    np.testing.assert_array_equal(b, b2)
    np.testing.assert_array_equal(_canonical(a[::-1].copy(), f.left, BOARD), a)
    # corner 0 is next to the dark outer square (the simulator's convention)
    c = a.reshape(6, 9, 2)
    q = c[0, 0] - 0.5 * (c[0, 1] - c[0, 0]) - 0.5 * (c[1, 0] - c[0, 0])
    assert f.left[int(np.rint(q[1])), int(np.rint(q[0]))] < 100
    # symmetric board (cols + rows even): the right view follows the left one
    even = Chessboard(8, 6, 0.02)
    pts = np.random.default_rng(0).uniform(0, 100, (48, 2)).astype(np.float32)
    _, right = _orient_pair(pts, pts[::-1].copy(), f.left, f.right, even)
    np.testing.assert_array_equal(right, pts)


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
    with pytest.raises(CalibrationError, match=r"no left_NNN.png/right_NNN.png pairs"):
        calibrate_stereo_dir(tmp_path, BOARD)
    with pytest.raises(FileAccessError, match=r"images: got .*nope"):
        calibrate_stereo_dir(tmp_path / "nope", BOARD)
