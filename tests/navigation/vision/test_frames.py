"""StereoFrame validation, the FrameSource interface and recorded PNG pairs."""

import cv2
import numpy as np
import pytest

from navigation.vision.frames import (
    FrameSource,
    ImagePairSource,
    StereoFrame,
    find_image_pairs,
    read_gray,
)
from planning.errors import FileAccessError, FileFormatError, InputError, ShapeError


def img(h=48, w=64, value=0, dtype=np.uint8):
    return np.full((h, w), value, dtype)


def test_valid_frame():
    f = StereoFrame(img(), img(value=3), timestamp=0.5, index=7)
    assert f.shape == (48, 64)
    assert f.image_size == (64, 48)
    assert f.timestamp == 0.5 and f.index == 7
    assert StereoFrame(img(), img(), np.float32(1.0), np.int64(2)).index == 2


@pytest.mark.parametrize(
    ("left", "right", "pattern"),
    [
        (
            np.zeros((48, 64, 3), np.uint8),
            img(),
            r"left: got shape \(48, 64, 3\) \(3 channels\), expected a 2-D",
        ),
        (img(), np.zeros((48, 64, 4), np.uint8), r"right: .*\(4 channels\)"),
        (img(), img(dtype=np.uint16), r"right: got dtype uint16, expected dtype uint8"),
        (img(dtype=np.float32), img(), r"left: got dtype float32"),
        (
            img(),
            img(h=40),
            r"right: got shape \(40, 64\), expected the shape of the left image \(48, 64\)",
        ),
        (np.zeros(64, np.uint8), img(), r"left: got shape \(64,\)"),
        (np.zeros((0, 64), np.uint8), img(), r"left: .*non-empty"),
        ([[0, 1]], img(), r"left: got list, expected a numpy array"),
    ],
)
def test_bad_images(left, right, pattern):
    with pytest.raises(ShapeError, match=pattern):
        StereoFrame(left, right)


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"timestamp": float("nan")}, r"timestamp: got nan, expected a finite time"),
        ({"timestamp": "soon"}, r"timestamp"),
        ({"index": -1}, r"index: got -1, expected an integer ≥ 0"),
        ({"index": 1.5}, r"index: got 1.5"),
        ({"index": True}, r"index"),
    ],
)
def test_bad_metadata(kwargs, pattern):
    with pytest.raises(InputError, match=pattern):
        StereoFrame(img(), img(), **kwargs)


def test_frame_source_interface():
    with pytest.raises(TypeError):
        FrameSource()

    class Three(FrameSource):
        def __init__(self):
            self.n = 0
            self.closed = False

        def read(self):
            self.n += 1
            return None if self.n > 3 else StereoFrame(img(), img(), self.n / 10, self.n - 1)

        def close(self):
            self.closed = True

    with Three() as src:
        frames = list(src)
    assert [f.index for f in frames] == [0, 1, 2]
    assert src.closed


def _write_pairs(d, numbers, rng):
    for n in numbers:
        cv2.imwrite(str(d / f"left_{n}.png"), rng.integers(0, 255, (30, 40), dtype=np.uint8))
        cv2.imwrite(str(d / f"right_{n}.png"), rng.integers(0, 255, (30, 40), dtype=np.uint8))


def test_image_pair_source(tmp_path):
    rng = np.random.default_rng(0)
    _write_pairs(tmp_path, ["000", "002", "010", "1"], rng)
    cv2.imwrite(str(tmp_path / "left_099.png"), img())  # unpaired: ignored
    (tmp_path / "notes.txt").write_text("x")
    names = [n for n, _, _ in find_image_pairs(tmp_path)]
    assert names == ["000", "1", "002", "010"]
    with ImagePairSource(tmp_path, fps=10.0) as src:
        assert len(src) == 4
        frames = list(src)
    assert [f.timestamp for f in frames] == [0.0, 0.1, 0.2, 0.3]
    assert [f.index for f in frames] == [0, 1, 2, 3]
    np.testing.assert_array_equal(frames[3].left, cv2.imread(str(tmp_path / "left_010.png"), 0))
    src = ImagePairSource(
        [(tmp_path / "left_000.png", tmp_path / "right_000.png")], timestamps=[12.5]
    )
    assert src.read().timestamp == 12.5
    assert src.read() is None


def test_color_and_16_bit_files(tmp_path):
    color = tmp_path / "c.png"
    cv2.imwrite(str(color), np.zeros((10, 12, 3), np.uint8))
    with pytest.raises(
        ShapeError, match=r"left: got 3 channels, expected a single-channel .*to_gray"
    ):
        read_gray(color, field="left")
    gray = read_gray(color, field="left", to_gray=True)
    assert gray.shape == (10, 12) and gray.dtype == np.uint8
    deep = tmp_path / "d.png"
    cv2.imwrite(str(deep), np.zeros((10, 12), np.uint16))
    with pytest.raises(ShapeError, match=r"right: got dtype uint16, expected an 8-bit image"):
        read_gray(deep, field="right")
    src = ImagePairSource([(color, color)])
    with pytest.raises(ShapeError, match=r"left: got 3 channels"):
        src.read()
    assert ImagePairSource([(color, color)], to_gray=True).read().shape == (10, 12)


def test_unreadable_inputs(tmp_path):
    with pytest.raises(
        FileAccessError, match=r"images: got .*missing, expected an existing directory"
    ):
        ImagePairSource(tmp_path / "missing")
    with pytest.raises(
        FileAccessError, match=r"left: got .*x.png, expected an existing image file"
    ):
        read_gray(tmp_path / "x.png", field="left")
    fake = tmp_path / "fake.png"
    fake.write_text("not a png")
    with pytest.raises(FileFormatError, match=r"fake.png: not a readable image"):
        read_gray(fake, field="left")
    with pytest.raises(InputError, match=r"fps: got 0"):
        ImagePairSource([], fps=0.0)
    with pytest.raises(InputError, match=r"timestamps: got 2 values, expected one per pair \(0\)"):
        ImagePairSource([], timestamps=[0.0, 1.0])
