"""Stereo rig YAML (OpenCV FileStorage): round trip, compatibility and malformed fields."""

import os

import cv2
import numpy as np
import pytest

from navigation.vision.camera import bumblebee2
from navigation.vision.rig_io import load_rig, rig_from_yaml, rig_to_yaml, save_rig
from planning.errors import FileAccessError, FileFormatError, InputError, UnitsError


@pytest.fixture(scope="module")
def rig():
    return bumblebee2()


@pytest.fixture(scope="module")
def text(rig):
    return rig_to_yaml(rig)


def assert_same_rig(a, b, tol=1e-12):
    for ca, cb in ((a.left, b.left), (a.right, b.right)):
        np.testing.assert_allclose(ca.K, cb.K, atol=tol)
        np.testing.assert_allclose(ca.dist, cb.dist, atol=tol)
        assert ca.image_size == cb.image_size
    np.testing.assert_allclose(a.R, b.R, atol=tol)
    np.testing.assert_allclose(a.T, b.T, atol=tol)


def test_round_trip(tmp_path, rig):
    path = save_rig(rig, tmp_path / "rig.yaml", rms_px=0.21)
    back = load_rig(path)
    assert_same_rig(rig, back)
    # nothing but the file in the directory (the temporary file was renamed)
    assert os.listdir(tmp_path) == ["rig.yaml"]
    # the file is plain OpenCV FileStorage with T in millimetres
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    np.testing.assert_allclose(fs.getNode("T").mat().ravel(), [-120.0, 0.0, 0.0])
    np.testing.assert_allclose(fs.getNode("K1").mat(), rig.left.K)
    assert fs.getNode("rms_px").real() == pytest.approx(0.21)
    assert fs.getNode("T_units").string() == "mm"
    fs.release()


def test_overwrite_is_atomic(tmp_path, rig):
    path = tmp_path / "rig.yaml"
    path.write_text("old")
    save_rig(rig, path)
    assert_same_rig(load_rig(path), rig)
    with pytest.raises(FileAccessError, match=r"path: .*existing directory"):
        save_rig(rig, tmp_path / "missing" / "rig.yaml")
    with pytest.raises(InputError, match=r"rig: got str, expected a StereoRig"):
        save_rig("rig", path)


def _opencv_style_file(path, rig, T_scale=1000.0, size_as_matrix=False):
    """What a cv2.stereoCalibrate user writes: M1/D1/M2/D2/R/T, Size as a sequence."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("M1", np.array(rig.left.K))
    fs.write("D1", np.array(rig.left.dist).reshape(5, 1))
    fs.write("M2", np.array(rig.right.K))
    fs.write("D2", np.array(rig.right.dist).reshape(1, 5))
    fs.write("R", np.array(rig.R))
    fs.write("T", np.array(rig.T).reshape(3, 1) * T_scale)
    if size_as_matrix:
        fs.write("imageSize", np.array([[640, 480]], np.int32))
    else:
        fs.startWriteStruct("imageSize", cv2.FileNode_SEQ | cv2.FileNode_FLOW)
        fs.write("", 640)
        fs.write("", 480)
        fs.endWriteStruct()
    fs.release()
    return path


@pytest.mark.parametrize("size_as_matrix", [False, True])
def test_reads_opencv_sample_names(tmp_path, rig, size_as_matrix):
    path = _opencv_style_file(tmp_path / "extrinsics.yml", rig, size_as_matrix=size_as_matrix)
    assert_same_rig(load_rig(path), rig)


def test_rodrigues_R_and_metre_units(rig, text):
    rvec = cv2.Rodrigues(np.array(rig.R))[0].ravel()
    alt = text.replace("T_units: mm", "T_units: m").replace(
        "[ -120., 0., 0. ]", "[ -0.12, 0., 0. ]"
    )
    r_start = alt.index("R: !!opencv-matrix")
    r_end = alt.index("T: !!opencv-matrix")
    alt = (
        alt[:r_start]
        + "R: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: ["
        + ", ".join(repr(float(v)) for v in rvec)
        + "]\n"
        + alt[r_end:]
    )
    back = rig_from_yaml(alt)
    assert_same_rig(back, rig, tol=1e-9)


def _replace_field(text, key, block):
    """Replace the YAML block of ``key`` (up to the next top-level key) by ``block``."""
    lines = text.splitlines()
    out, skip = [], False
    for line in lines:
        if line.startswith(f"{key}:"):
            skip = True
            if block:
                out.append(block)
            continue
        if skip and (line.startswith(" ") or not line.strip()):
            continue
        skip = False
        out.append(line)
    return "\n".join(out) + "\n"


def _mat(rows, cols, data):
    return f"!!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {data} ]"


@pytest.mark.parametrize("key", ["K1", "D1", "K2", "D2", "R", "T", "image_size"])
def test_missing_field(text, key):
    with pytest.raises(FileFormatError, match=rf"{key}: expected a '{key}' entry .*missing field"):
        rig_from_yaml(_replace_field(text, key, None), "rig.yaml")


@pytest.mark.parametrize(
    ("key", "block", "error", "pattern"),
    [
        ("K1", "K1: " + _mat(2, 4, "1, 2, 3, 4, 5, 6, 7, 8"), FileFormatError, r"K1: got 8 values"),
        (
            "K1",
            "K1: " + _mat(3, 3, "0, 0, 320, 0, 0, 240, 0, 0, 1"),
            FileFormatError,
            r"K1: .*singular K",
        ),
        (
            "K2",
            "K2: " + _mat(3, 3, "800, 0, 320, 0, 800, .nan, 0, 0, 1"),
            FileFormatError,
            r"K2: .*finite",
        ),
        ("D1", "D1: " + _mat(1, 3, "0.1, 0.0, 0.0"), FileFormatError, r"D1: got 3 values"),
        (
            "D2",
            "D2: " + _mat(1, 8, "0, 0, 0, 0, 0, 0.2, 0, 0"),
            FileFormatError,
            r"D2: .*non-zero beyond k3",
        ),
        (
            "R",
            "R: " + _mat(3, 3, "2, 0, 0, 0, 2, 0, 0, 0, 2"),
            FileFormatError,
            r"R: .*rotation matrix",
        ),
        (
            "T",
            "T: " + _mat(3, 1, "-0.12, 0, 0"),
            UnitsError,
            r"T: got \|T\| = 0.12, expected millimetres",
        ),
        ("T", "T: " + _mat(2, 1, "-120, 0"), FileFormatError, r"T: got 2 values"),
        ("T", "T: hello", FileFormatError, r"T: .*opencv-matrix"),
        ("image_size", "image_size: [ 640 ]", FileFormatError, r"image_size: got \[640.0\]"),
        ("image_size", "image_size: [ 640, -480 ]", FileFormatError, r"image_size: .*positive"),
        ("image_size", "image_size: [ 64, 48 ]", FileFormatError, r"K1.*principal point"),
        ("T_units", "T_units: inch", FileFormatError, r"T_units: got inch, expected 'mm' or 'm'"),
    ],
)
def test_malformed_field(text, key, block, error, pattern):
    with pytest.raises(error, match=pattern):
        rig_from_yaml(_replace_field(text, key, block), "rig.yaml")


def test_eight_zero_padded_coefficients_accepted(text, rig):
    block = "D1: " + _mat(1, 8, ", ".join(repr(float(v)) for v in rig.left.dist) + ", 0, 0, 0")
    back = rig_from_yaml(_replace_field(text, "D1", block))
    np.testing.assert_allclose(back.left.dist, rig.left.dist)


def test_unreadable_files(tmp_path):
    with pytest.raises(FileAccessError, match=r"rig: got .*nope.yaml, expected an existing rig"):
        load_rig(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("%YAML:1.0\nK1: [1, 2\n")
    with pytest.raises(FileFormatError, match=r"bad.yaml: not OpenCV FileStorage YAML"):
        load_rig(bad)
    binary = tmp_path / "bin.yaml"
    binary.write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(FileFormatError, match=r"cannot read as text"):
        load_rig(binary)
