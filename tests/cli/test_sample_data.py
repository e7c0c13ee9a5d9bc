"""``dentnav sample-data``: write the data, then ``track`` and ``calibrate stereo`` on it."""

import json

import numpy as np
import pytest

from dentnav.cli import main
from navigation.vision.camera import bumblebee2
from navigation.vision.rig_io import load_rig

RIG = bumblebee2()


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    d = tmp_path_factory.mktemp("sample") / "new"  # a directory that does not exist yet
    assert main(["sample-data", str(d), "--pairs", "9", "--seed", "3"]) == 0
    return d


def test_files(sample):
    assert (sample / "rig.yaml").is_file() and (sample / "truth.json").is_file()
    assert (sample / "left.png").is_file() and (sample / "right.png").is_file()
    names = sorted(p.name for p in (sample / "chessboard").iterdir())
    assert names == sorted([f"left_{k:03d}.png" for k in range(9)] + [f"right_{k:03d}.png" for k in range(9)])  # fmt: skip
    assert not list(sample.rglob(".*.tmp"))  # atomic writes left no temporary file
    rig = load_rig(sample / "rig.yaml")
    np.testing.assert_allclose(rig.T, RIG.T, atol=1e-12)


def test_text_prints_the_commands(tmp_path, capsys):
    assert main(["sample-data", str(tmp_path), "--pairs", "8"]) == 0  # an empty directory
    text = capsys.readouterr().out
    assert f"dentnav track --rig {tmp_path / 'rig.yaml'}" in text
    assert f"dentnav calibrate stereo --images {tmp_path / 'chessboard'} --board 9x6" in text


def _track(rig_path, d, capsys):
    argv = ["track", "--rig", str(rig_path), "--left", str(d / "left.png"),
            "--right", str(d / "right.png"), "--json"]  # fmt: skip
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)["markers"]


def test_track_finds_the_markers(sample, capsys):
    truth = {m["name"]: np.array(m["T_cam_marker"]) for m in json.loads((sample / "truth.json").read_text())["markers"]}  # fmt: skip
    found = _track(sample / "rig.yaml", sample, capsys)
    assert [m["name"] for m in found] == ["T", "L", "Seven"] == list(truth)
    for m in found:
        assert m["status"] == "ok"
        T = np.array(m["T_cam_marker"])
        np.testing.assert_allclose(T[:3, 3], truth[m["name"]][:3, 3], atol=1.0)  # [mm]
        np.testing.assert_allclose(T[:3, :3], truth[m["name"]][:3, :3], atol=0.02)


def test_calibrate_stereo_recovers_the_rig_and_tracks_with_it(sample, capsys):
    calibrated = sample / "rig_calibrated.yaml"
    argv = ["calibrate", "stereo", "--images", str(sample / "chessboard"), "--board", "9x6",
            "--square", "20", "--out", str(calibrated), "--json"]  # fmt: skip
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    assert len(report["pairs_used"]) == 9 and report["verdict"] == "good"
    assert report["baseline_mm"] == pytest.approx(RIG.baseline * 1000.0, abs=0.5)
    assert report["focal_px"]["left"][0] == pytest.approx(RIG.left.fx, rel=0.005)
    assert report["focal_px"]["right"][0] == pytest.approx(RIG.right.fx, rel=0.005)
    # the calibrated rig tracks the same markers to within a millimetre of the true one's
    with_true = _track(sample / "rig.yaml", sample, capsys)
    with_calibrated = _track(calibrated, sample, capsys)
    for a, b in zip(with_true, with_calibrated):
        assert b["status"] == "ok"
        np.testing.assert_allclose(
            np.array(b["T_cam_marker"])[:3, 3], np.array(a["T_cam_marker"])[:3, 3], atol=1.0
        )


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--pairs", "3"], "--pairs: got 3, expected 8 to 50"),
        (["--seed", "-1"], "--seed: got -1, expected an integer 0–"),
    ],
)
def test_bad_flags_write_nothing(tmp_path, capsys, argv, message):
    d = tmp_path / "out"
    assert main(["sample-data", str(d), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dentnav: error: ") and message in err and err.count("\n") == 1
    assert not d.exists()


def test_directory_refused(tmp_path, capsys):
    (tmp_path / "note.txt").write_text("mine")
    assert main(["sample-data", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "DIR: got" in err and "a new or empty directory (or --force)" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["note.txt"]
    assert main(["sample-data", str(tmp_path / "note.txt")]) == 2
    assert "expected a directory" in capsys.readouterr().err
    # --force writes beside what is there; --json gives the paths and the commands to run next
    assert main(["sample-data", str(tmp_path), "--pairs", "8", "--force", "--json"]) == 0
    assert (tmp_path / "rig.yaml").is_file() and (tmp_path / "note.txt").read_text() == "mine"
    report = json.loads(capsys.readouterr().out)
    assert report["rig"] == str(tmp_path / "rig.yaml") and report["pairs"] == 8
    assert report["board"] == "9x6" and report["square_mm"] == 20.0
    assert [c.split()[:3] for c in report["commands"]] == [
        ["dentnav", "track", "--rig"],
        ["dentnav", "calibrate", "stereo"],
        ["dentnav", "track", "--rig"],
    ]
