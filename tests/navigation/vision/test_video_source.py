"""Stereo frames from two video files written here with cv2.VideoWriter (lossless FFV1)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from navigation.vision.video_source import VideoStereoSource, to_mono8
from planning.errors import DeviceError, FileAccessError, FileFormatError, ShapeError


def _images(n: int, size: tuple[int, int], seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    w, h = size
    out = []
    for i in range(n):
        img = rng.integers(0, 40, (h, w), dtype=np.uint8)
        cv2.circle(img, (10 + 3 * i, h // 2), 4, 250, -1)  # a moving bright spot
        out.append(img)
    return out


def _write(path: Path, images: list[np.ndarray], fps: float = 48.0, color: bool = True) -> Path:
    h, w = images[0].shape
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), fps, (w, h), color)
    assert writer.isOpened(), "FFV1 writer unavailable in this OpenCV build"
    for img in images:
        writer.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if color else img)
    writer.release()
    return path


def test_two_files_give_the_exact_mono_pairs(tmp_path):
    left = _images(6, (64, 48), seed=1)
    right = _images(6, (64, 48), seed=2)
    lp = _write(tmp_path / "left.avi", left)
    rp = _write(tmp_path / "right.avi", right, color=False)
    with VideoStereoSource(lp, rp) as src:
        assert src.image_size == (64, 48) and src.fps == pytest.approx(48.0)
        frames = list(src)
    assert len(frames) == 6
    for i, f in enumerate(frames):
        assert f.left.dtype == np.uint8 and f.left.ndim == 2
        np.testing.assert_array_equal(f.left, left[i])  # lossless codec → exact
        np.testing.assert_array_equal(f.right, right[i])
        assert f.index == i and f.timestamp == pytest.approx(i / 48.0)


def test_fps_override_sets_timestamps(tmp_path):
    imgs = _images(3, (32, 24), seed=3)
    lp, rp = _write(tmp_path / "l.avi", imgs), _write(tmp_path / "r.avi", imgs)
    with VideoStereoSource(lp, rp, fps=10.0) as src:
        assert [f.timestamp for f in src] == pytest.approx([0.0, 0.1, 0.2])


def test_different_lengths_raise_at_the_end(tmp_path):
    lp = _write(tmp_path / "l.avi", _images(5, (32, 24), seed=4))
    rp = _write(tmp_path / "r.avi", _images(3, (32, 24), seed=5))
    src = VideoStereoSource(lp, rp)
    assert src.frame_counts == (5, 3)
    got = [src.read() for _ in range(3)]
    assert all(f is not None for f in got)
    with pytest.raises(
        FileFormatError, match=r"right video ended after 3 frames.*differ in length"
    ):
        src.read()
    assert src.read() is None  # ended; no second error
    src.close()


def test_different_frame_sizes_raise_at_open(tmp_path):
    lp = _write(tmp_path / "l.avi", _images(2, (64, 48), seed=6))
    rp = _write(tmp_path / "r.avi", _images(2, (32, 24), seed=7))
    with pytest.raises(
        ShapeError, match=r"right: got 32×24 px.*expected the left frame size 64×48"
    ):
        VideoStereoSource(lp, rp)


def test_missing_file_and_bad_file_and_missing_device(tmp_path):
    lp = _write(tmp_path / "l.avi", _images(2, (32, 24), seed=8))
    with pytest.raises(FileAccessError, match=r"right: got .*nope.avi, expected an existing video"):
        VideoStereoSource(lp, tmp_path / "nope.avi")
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"this is not a video" * 10)
    with pytest.raises(FileFormatError, match=r"cannot decode"):
        VideoStereoSource(lp, junk)
    with pytest.raises(DeviceError, match=r"left camera '57' cannot be opened"):
        VideoStereoSource(57, 58)


def test_to_mono8_conversions():
    bgr = np.zeros((4, 5, 3), np.uint8)
    bgr[..., 2] = 200  # red
    g = to_mono8(bgr)
    assert g.shape == (4, 5) and g.dtype == np.uint8 and int(g[0, 0]) == round(0.299 * 200)
    assert to_mono8(np.full((2, 2), 0xAB12, np.uint16))[0, 0] == 0xAB
    with pytest.raises(ShapeError, match=r"dtype float32"):
        to_mono8(np.zeros((2, 2), np.float32))
