"""Pose stacks: files of stacked 4×4 rows / .npy, and the exact vs fast rigidity checks."""

import numpy as np
import pytest

from navigation.calibration.pose_stack import (
    POSE_ORTHO_TOL,
    as_pose_stack,
    load_poses,
    rows_rigid,
    save_poses,
)
from navigation.sim.pivot import PivotSimulation
from planning.errors import FileAccessError, FileFormatError, InputError, ShapeError, TransformError


def rows(T):
    X = T.reshape(len(T), 16)
    with np.errstate(invalid="ignore"):
        return X, X.mean(axis=0), X.T @ X / len(X)


def test_fast_check_agrees_with_exact_check():
    rng = np.random.default_rng(0)
    T = PivotSimulation().poses(50, rng)
    assert rows_rigid(*rows(T), POSE_ORTHO_TOL)
    assert as_pose_stack(T) is not None
    cases = {
        "scaled": lambda A: A[:3, :3].__imul__(1.001),
        "reflected": lambda A: A[:3, 2].__imul__(-1),
        "nan": lambda A: A.__setitem__((0, 3), np.nan),
        "inf": lambda A: A.__setitem__((2, 3), np.inf),
        "last row": lambda A: A.__setitem__((3, 0), 1e-3),
        "sheared": lambda A: A.__setitem__((0, 1), A[0, 1] + 1e-3),
    }
    for name, corrupt in cases.items():
        bad = T.copy()
        corrupt(bad[17])
        with np.errstate(invalid="ignore"):
            assert not rows_rigid(*rows(bad), POSE_ORTHO_TOL), name
        with pytest.raises(TransformError, match=r"T_cam_marker\[17\]"):
            as_pose_stack(bad)


def test_pose_stack_inputs():
    T = PivotSimulation().poses(5, np.random.default_rng(1))
    np.testing.assert_array_equal(as_pose_stack(list(T)), T)
    np.testing.assert_array_equal(as_pose_stack(T.astype(np.float32)), T.astype(np.float32))
    with pytest.raises(ShapeError, match=r"shape \(4, 4\), expected shape \(N, 4, 4\)"):
        as_pose_stack(T[0])
    with pytest.raises(TransformError, match=r"probe\[1\]"):
        as_pose_stack([T[0], T[1] * 2], name="probe")


def test_text_round_trip_in_mm(tmp_path):
    T = PivotSimulation().poses(25, np.random.default_rng(0))
    path = save_poses(tmp_path / "poses.txt", T)
    lines = path.read_text().splitlines()
    assert len(lines) == 100
    assert abs(float(lines[0].split()[3]) - T[0, 0, 3] * 1000) < 1e-6  # stored in mm
    np.testing.assert_allclose(load_poses(path), T, atol=1e-12)
    save_poses(tmp_path / "m.txt", T, units="m")
    np.testing.assert_allclose(load_poses(tmp_path / "m.txt", units="m"), T, atol=1e-12)


def test_directory_and_npy(tmp_path):
    T = PivotSimulation().poses(12, np.random.default_rng(1))
    d = tmp_path / "PivotCalibration"
    d.mkdir()
    for k, Tk in enumerate(T):  # one matrix per file, as scikit-surgery records them
        save_poses(d / f"{1378476416922755200 + k}.txt", Tk[None])
    np.testing.assert_allclose(load_poses(d), T, atol=1e-12)
    np.save(tmp_path / "p.npy", T)
    np.testing.assert_allclose(load_poses(tmp_path / "p.npy", units="m"), T)


def test_comments_and_commas(tmp_path):
    T = np.eye(4)
    text = "# header\n1, 0, 0, 10\n0 1 0 20  # row 2\n\n0 0 1 30\n0 0 0 1\n"
    (tmp_path / "a.txt").write_text(text)
    np.testing.assert_allclose(load_poses(tmp_path / "a.txt")[0][:3, 3], [0.01, 0.02, 0.03])
    del T


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("1 0 0 0\n0 1 0 0\n0 0 1 0\n", r"rows: got 3, expected a non-zero multiple of 4"),
        ("", "rows: got 0"),
        ("1 0 0 0\n0 1 0 x\n0 0 1 0\n0 0 0 1\n", r"line 2: got 0 1 0 x, expected 4 numbers"),
        ("1 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", r"line 1: got 3 numbers, expected 4"),
    ],
)
def test_malformed_text(tmp_path, content, match):
    (tmp_path / "bad.txt").write_text(content)
    with pytest.raises(FileFormatError, match=match):
        load_poses(tmp_path / "bad.txt")


def test_unreadable_files(tmp_path):
    with pytest.raises(FileAccessError, match="expected an existing file"):
        load_poses(tmp_path / "missing.txt")
    (tmp_path / "bin.txt").write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(FileFormatError, match="not a text file"):
        load_poses(tmp_path / "bin.txt")
    np.save(tmp_path / "wrong.npy", np.zeros((3, 3, 4)))
    with pytest.raises(
        FileFormatError, match=r"got float64 \(3, 3, 4\), expected numbers \(N, 4, 4\)"
    ):
        load_poses(tmp_path / "wrong.npy")
    (tmp_path / "corrupt.npy").write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(FileFormatError, match=r"unreadable \.npy"):
        load_poses(tmp_path / "corrupt.npy")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileFormatError, match="no pose files"):
        load_poses(tmp_path / "empty")
    with pytest.raises(InputError, match="units: got cm"):
        load_poses(tmp_path / "wrong.npy", units="cm")
    with pytest.raises(InputError, match="units: got inch"):
        save_poses(tmp_path / "x.txt", np.eye(4)[None], units="inch")
    with pytest.raises(ShapeError, match=r"\(N, 4, 4\)"):
        save_poses(tmp_path / "x.txt", np.eye(4))
