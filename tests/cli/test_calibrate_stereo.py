"""``dentnav calibrate stereo`` on simulated chessboard PNG pairs and on real photographs."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from dentnav.cli import main
from navigation.sim.camera import SimulatedStereoCamera, chessboard_poses
from navigation.vision.camera import bumblebee2
from navigation.vision.rig_io import load_rig


@pytest.fixture(scope="module")
def images(tmp_path_factory):
    d = tmp_path_factory.mktemp("board_pairs")
    rig = bumblebee2()
    cam = SimulatedStereoCamera(rig, seed=21)
    for k, T in enumerate(chessboard_poses(rig, 9, 6, 0.02, 10, seed=21)):
        frame = cam.render_chessboard(T, 9, 6, 0.02)
        cv2.imwrite(str(d / f"left_{k:03d}.png"), frame.left)
        cv2.imwrite(str(d / f"right_{k:03d}.png"), frame.right)
    cv2.imwrite(str(d / "left_099.png"), np.full((480, 640), 70, np.uint8))  # no partner
    return d


def args(images, out, *extra):
    return ["calibrate", "stereo", "--images", str(images), "--board", "9x6", "--square", "20",
            "--out", str(out), "--min-pairs", "8", *extra]  # fmt: skip


def test_json_output_and_rig_file(images, tmp_path, capsys):
    out = tmp_path / "rig.yaml"
    assert main(args(images, out, "--json")) == 0
    report = json.loads(capsys.readouterr().out)
    for key in (
        "out", "rms_px", "rms_left_px", "rms_right_px", "verdict", "pairs_used",
        "pairs_rejected", "per_view_errors_px", "baseline_mm", "T_mm", "focal_px", "image_size",
    ):  # fmt: skip
        assert key in report
    assert report["baseline_mm"] == pytest.approx(120.0, abs=0.5)
    assert report["rms_px"] < 0.3 and report["verdict"] == "good"
    assert len(report["pairs_used"]) == 10 and report["pairs_rejected"] == []
    assert report["image_size"] == [640, 480]
    assert report["focal_px"]["left"][0] == pytest.approx(810.81, rel=0.005)
    rig = load_rig(out)
    assert rig.baseline == pytest.approx(report["baseline_mm"] / 1000.0, abs=1e-9)
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    assert fs.getNode("rms_px").real() == pytest.approx(report["rms_px"])
    fs.release()


def test_text_output(images, tmp_path, capsys):
    out = tmp_path / "rig.yaml"
    assert main(args(images, out)) == 0
    text = capsys.readouterr().out
    assert "RMS reprojection error:" in text and "px (good" in text
    assert "baseline 1" in text and f"wrote {out}" in text


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("--board", "9by6"), "--board: got 9by6, expected COLSxROWS inner corners"),
        (("--square", "-20"), "--square: got -20"),
        (("--board", "6x6"), "board: got 6x6, expected cols ≠ rows"),
        (("--min-pairs", "11"), "found in both images of 10 of 10 pairs; need at least 11"),
    ],
)
def test_errors_are_one_line_and_write_nothing(images, tmp_path, capsys, change, message):
    out = tmp_path / "rig.yaml"
    argv = args(images, out)
    i = argv.index(change[0])
    argv[i + 1] = change[1]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("dentnav: error: ") and message in err
    assert err.count("\n") == 1
    assert not out.exists()


def test_missing_directory(tmp_path, capsys):
    assert main(args(tmp_path / "nope", tmp_path / "rig.yaml")) == 2
    assert "images: got" in capsys.readouterr().err


def test_out_is_checked_before_the_images_are_read(images, tmp_path, capsys):
    for out, expected in (
        (tmp_path / "no" / "rig.yaml", "expected a path in an existing directory"),
        (tmp_path, "expected a file path, not a directory"),
    ):
        assert main(args(tmp_path / "nope", out)) == 2  # the bad --out is reported first
        err = capsys.readouterr().err
        assert err.startswith("dentnav: error: --out: got ") and expected in err
        assert err.count("\n") == 1


PHOTOS = Path(__file__).resolve().parents[1] / "data" / "stereo_chessboard_opencv"


def test_real_photographs(tmp_path, capsys):
    """OpenCV's sample pairs (``leftNN.jpg``), glare on two of them: all 13 used."""
    out = tmp_path / "rig.yaml"
    argv = ["calibrate", "stereo", "--images", str(PHOTOS), "--board", "9x6", "--square", "25",
            "--out", str(out), "--json"]  # fmt: skip
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    assert len(report["pairs_used"]) == 13 and report["pairs_rejected"] == []
    assert report["rms_px"] < 0.6 and report["verdict"] == "good"
    assert report["image_size"] == [640, 480]
    assert load_rig(out).baseline == pytest.approx(report["baseline_mm"] / 1000.0, abs=1e-9)
