"""``dentnav track``: recorded PNG pair + rig YAML → one JSON object with the markers."""

import json

import cv2
import numpy as np
import pytest

from dentnav.cli import main
from navigation.markers.geometry import default_markers, save_marker
from navigation.sim.bench_tracking import make_scenes, render
from navigation.sim.camera import SimulatedStereoCamera
from navigation.vision.camera import bumblebee2
from navigation.vision.rig_io import save_rig

RIG = bumblebee2()


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp("pair")
    markers = default_markers()
    scene = make_scenes(RIG, markers, 1, seed=21)[0]
    frame = render(SimulatedStereoCamera(RIG, seed=21), markers, [scene], stray=3)[0]
    cv2.imwrite(str(d / "left.png"), frame.left)
    cv2.imwrite(str(d / "right.png"), frame.right)
    save_rig(RIG, d / "rig.yaml")
    return d, scene


def _args(d, *extra):
    return ["track", "--rig", str(d / "rig.yaml"), "--left", str(d / "left.png"),
            "--right", str(d / "right.png"), *extra]  # fmt: skip


def test_track_json(recorded, capsys):
    d, scene = recorded
    assert main(_args(d, "--json")) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) >= {"markers", "points_mm"}
    assert [m["name"] for m in data["markers"]] == ["T", "L", "Seven"]
    assert len(data["points_mm"]) >= 15
    for m, T in zip(data["markers"], scene):
        assert set(m) == {"name", "status", "T_cam_marker", "rms_mm", "leds_used"}
        assert m["status"] == "ok" and m["leds_used"] == [0, 1, 2, 3, 4]
        T_mm = np.array(m["T_cam_marker"])
        np.testing.assert_allclose(T_mm[:3, 3], T[:3, 3] * 1000.0, atol=1.0)  # mm
        np.testing.assert_allclose(T_mm[:3, :3], T[:3, :3], atol=0.02)
        assert 0 <= m["rms_mm"] < 0.5


def test_track_text_and_custom_markers(recorded, tmp_path, capsys):
    d, _ = recorded
    assert main(_args(d)) == 0
    assert "T" in capsys.readouterr().out
    path = save_marker(default_markers()[1], tmp_path / "L.json")
    assert main(_args(d, "--markers", str(path), "--json")) == 0
    data = json.loads(capsys.readouterr().out)
    assert [m["name"] for m in data["markers"]] == ["L"] and data["markers"][0]["status"] == "ok"


def test_dark_pair_is_all_missing(recorded, tmp_path, capsys):
    d, _ = recorded
    black = np.zeros((480, 640), np.uint8)
    cv2.imwrite(str(tmp_path / "l.png"), black)
    cv2.imwrite(str(tmp_path / "r.png"), black)
    args = ["track", "--rig", str(d / "rig.yaml"), "--left", str(tmp_path / "l.png"),
            "--right", str(tmp_path / "r.png"), "--json"]  # fmt: skip
    assert main(args) == 0
    data = json.loads(capsys.readouterr().out)
    assert [m["status"] for m in data["markers"]] == ["missing"] * 3
    assert all(m["T_cam_marker"] is None and m["rms_mm"] is None for m in data["markers"])
    assert data["points_mm"] == []


def _error(args, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("dentnav: error:") and "\n" not in err
    return err


def test_errors_are_one_line(recorded, tmp_path, capsys):
    d, _ = recorded
    rig, left, right = str(d / "rig.yaml"), str(d / "left.png"), str(d / "right.png")
    assert "left" in _error(["track", "--rig", rig, "--left", str(tmp_path / "no.png"),
                             "--right", right], capsys)  # fmt: skip
    rgb = tmp_path / "rgb.png"
    cv2.imwrite(str(rgb), np.zeros((480, 640, 3), np.uint8))
    assert "3 channels" in _error(
        ["track", "--rig", rig, "--left", str(rgb), "--right", right], capsys
    )
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((240, 320), np.uint8))
    small2 = tmp_path / "small2.png"
    cv2.imwrite(str(small2), np.zeros((240, 320), np.uint8))
    assert "shape" in _error(["track", "--rig", rig, "--left", small.as_posix(),
                              "--right", small2.as_posix()], capsys)  # fmt: skip
    assert "shape" in _error(["track", "--rig", rig, "--left", left, "--right", str(small)], capsys)
    bad_rig = tmp_path / "rig.yaml"
    bad_rig.write_text("%YAML:1.0\n---\nK1: 3\n")
    assert "K1" in _error(
        ["track", "--rig", str(bad_rig), "--left", left, "--right", right], capsys
    )
    bad_marker = tmp_path / "m.json"
    bad_marker.write_text(json.dumps({"name": "probe", "leds_mm": [[0, 0, 0], [1e-2, 0, 0],
                                                                   [0, 2e-2, 0]]}))  # fmt: skip
    err = _error(_args(d, "--markers", str(bad_marker)), capsys)
    assert "probe.leds_mm" in err and "metres" in err


def test_non_utf8_marker_file(recorded, tmp_path, capsys):
    d, _ = recorded
    bad = tmp_path / "latin1.json"
    bad.write_bytes('{"name": "sonde-\xe9"}'.encode("latin-1"))
    err = _error(_args(d, "--markers", str(bad)), capsys)
    assert "latin1.json: not UTF-8 text (byte 0xe9" in err


def test_marker_directory_and_duplicate_names(recorded, tmp_path, capsys):
    d, _ = recorded
    assert "expected a file, not a directory" in _error(
        _args(d, "--markers", str(tmp_path)), capsys
    )
    path = save_marker(default_markers()[1], tmp_path / "L.json")
    err = _error(_args(d, "--markers", str(path), str(path)), capsys)
    assert "--markers: got marker name 'L' given twice" in err


def test_same_image_left_and_right(recorded, tmp_path, capsys):
    d, _ = recorded
    rig, left = str(d / "rig.yaml"), str(d / "left.png")
    err = _error(["track", "--rig", rig, "--left", left, "--right", left], capsys)
    assert "--right: got " in err and "not the --left image again" in err
    copy = tmp_path / "copy.png"
    copy.write_bytes((d / "left.png").read_bytes())
    err = _error(["track", "--rig", rig, "--left", left, "--right", str(copy)], capsys)
    assert "pixel for pixel the --left image" in err


@pytest.mark.parametrize("value", ["-1", "-0.001", "nan", "inf"])
def test_bad_timestamp(recorded, capsys, value):
    d, _ = recorded
    err = _error(_args(d, f"--timestamp={value}"), capsys)
    assert f"--timestamp: got {value.lstrip('+')}" in err and "≥ 0 s" in err


def test_rig_directory_and_unreadable_image_name_the_flag(recorded, tmp_path, capsys):
    d, _ = recorded
    left, right = str(d / "left.png"), str(d / "right.png")
    err = _error(["track", "--rig", str(tmp_path), "--left", left, "--right", right], capsys)
    assert "--rig: got " in err and "not a directory" in err
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not a png")
    err = _error(["track", "--rig", str(d / "rig.yaml"), "--left", str(junk), "--right", right],
                 capsys)  # fmt: skip
    assert err.startswith("dentnav: error: --left:") and "not a readable image" in err
