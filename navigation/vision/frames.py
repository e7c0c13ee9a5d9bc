"""Stereo frames and frame sources: the seam between image acquisition and the tracker.

A :class:`StereoFrame` is one synchronised pair of 8-bit monochrome images (the
Bumblebee2 of paper III.B delivers 640×480 mono at 48 FPS).  Anything that yields
frames — the simulator, recorded PNG pairs, a real camera — is a :class:`FrameSource`.
"""

from __future__ import annotations

import abc
import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from navigation.vision.source import Source
from planning.errors import FileAccessError, FileFormatError, InputError, ShapeError

#: Frame rate of the Bumblebee2 BB2-BW-60 at 640×480 [Hz] (paper III.B).
BB2_FPS = 48.0


def _check_image(image: object, name: str) -> np.ndarray:
    """Validate one image of a pair: a 2-D ``uint8`` array (single channel)."""
    if not isinstance(image, np.ndarray):
        raise ShapeError(
            field=name, value=type(image).__name__, expected="a numpy array (H, W) of uint8"
        )
    if image.ndim != 2:
        if image.ndim == 3:
            got = f"shape {image.shape} ({image.shape[2]} channels)"
        else:
            got = f"shape {image.shape}"
        raise ShapeError(field=name, value=got, expected="a 2-D (H, W) single-channel image")
    if image.dtype != np.uint8:
        raise ShapeError(field=name, value=f"dtype {image.dtype}", expected="dtype uint8 (8-bit)")
    if image.shape[0] < 1 or image.shape[1] < 1:
        raise ShapeError(field=name, value=f"shape {image.shape}", expected="a non-empty image")
    return image


@dataclass(frozen=True, eq=False)
class StereoFrame:
    """One stereo pair.

    Attributes
    ----------
    left, right: (H, W) ``uint8`` images of the left and right camera, same shape.
    timestamp: acquisition time [s].
    index: frame number in its source (0-based).
    """

    left: np.ndarray
    right: np.ndarray
    timestamp: float = 0.0
    index: int = 0

    def __post_init__(self) -> None:
        left = _check_image(self.left, "left")
        right = _check_image(self.right, "right")
        if left.shape != right.shape:
            raise ShapeError(
                field="right",
                value=f"shape {right.shape}",
                expected=f"the shape of the left image {left.shape}",
            )
        try:
            t = float(self.timestamp)
        except (TypeError, ValueError):
            t = math.nan
        if not math.isfinite(t):
            raise InputError(field="timestamp", value=self.timestamp, expected="a finite time [s]")
        if isinstance(self.index, bool) or not isinstance(self.index, (int, np.integer)):
            raise InputError(field="index", value=self.index, expected="an integer ≥ 0")
        if self.index < 0:
            raise InputError(field="index", value=self.index, expected="an integer ≥ 0")
        object.__setattr__(self, "timestamp", t)
        object.__setattr__(self, "index", int(self.index))

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of both images [px]."""
        return self.left.shape  # type: ignore[return-value]

    @property
    def image_size(self) -> tuple[int, int]:
        """``(width, height)`` [px], the convention of :class:`~navigation.vision.camera.PinholeCamera`."""
        return (self.left.shape[1], self.left.shape[0])


class FrameSource(Source[StereoFrame]):
    """A stream of :class:`StereoFrame`; ``read()`` returns ``None`` at the end.

    Iterating yields frames until the end; sources are context managers that ``close()``
    on exit.
    """

    @abc.abstractmethod
    def read(self) -> StereoFrame | None:
        """The next frame, or ``None`` when the source is exhausted."""


def read_gray(path: str | os.PathLike[str], *, field: str, to_gray: bool = False) -> np.ndarray:
    """Read an 8-bit monochrome image file (PNG...), unchanged.

    A 3/4-channel file raises :class:`ShapeError` unless ``to_gray`` (then converted
    with ``cv2.cvtColor``); 16-bit files raise :class:`ShapeError`.
    """
    p = Path(path)
    if not p.is_file():
        raise FileAccessError(field=field, value=str(p), expected="an existing image file")
    image = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise FileFormatError("not a readable image", path=p, field=field)
    if image.ndim == 3:
        if not to_gray:
            raise ShapeError(
                f"{p}",
                field=field,
                value=f"{image.shape[2]} channels",
                expected="a single-channel (monochrome) image; pass to_gray=True to convert",
            )
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        image = cv2.cvtColor(image, code)
    if image.dtype != np.uint8:
        raise ShapeError(
            f"{p}", field=field, value=f"dtype {image.dtype}", expected="an 8-bit image (uint8)"
        )
    return image


_PAIR_RE = re.compile(r"^(left|right)_(\d+)\.png$", re.IGNORECASE)


def find_image_pairs(directory: str | os.PathLike[str]) -> list[tuple[str, Path, Path]]:
    """``(NNN, left, right)`` for every ``left_NNN.png`` with a ``right_NNN.png`` in ``directory``.

    Sorted by the number; unpaired files are ignored.  A missing directory raises
    :class:`FileAccessError`.
    """
    d = Path(directory)
    if not d.is_dir():
        raise FileAccessError(field="images", value=str(d), expected="an existing directory")
    found: dict[str, dict[str, Path]] = {}
    for entry in d.iterdir():
        m = _PAIR_RE.match(entry.name)
        if m and entry.is_file():
            found.setdefault(m.group(2), {})[m.group(1).lower()] = entry
    pairs = [(k, v["left"], v["right"]) for k, v in found.items() if len(v) == 2]
    return sorted(pairs, key=lambda item: (int(item[0]), item[0]))


class ImagePairSource(FrameSource):
    """Recorded stereo pairs from PNG files.

    Parameters
    ----------
    pairs: sequence of ``(left_path, right_path)``, or a directory holding
        ``left_NNN.png`` / ``right_NNN.png``.
    fps: frame rate used for the timestamps ``index / fps`` [Hz] when ``timestamps`` is None.
    timestamps: one acquisition time per pair [s].
    to_gray: convert 3-channel files to monochrome instead of refusing them.
    """

    def __init__(
        self,
        pairs: Sequence[tuple[str | os.PathLike[str], str | os.PathLike[str]]]
        | str
        | os.PathLike[str],
        *,
        fps: float = BB2_FPS,
        timestamps: Sequence[float] | None = None,
        to_gray: bool = False,
    ) -> None:
        if isinstance(pairs, (str, os.PathLike)):
            self.pairs = [(left, right) for _, left, right in find_image_pairs(pairs)]
        else:
            self.pairs = [(Path(a), Path(b)) for a, b in pairs]
        if not (math.isfinite(fps) and fps > 0):
            raise InputError(field="fps", value=fps, expected="a positive frame rate [Hz]")
        if timestamps is not None and len(timestamps) != len(self.pairs):
            raise InputError(
                field="timestamps",
                value=f"{len(timestamps)} values",
                expected=f"one per pair ({len(self.pairs)})",
            )
        self.fps = float(fps)
        self.timestamps = None if timestamps is None else [float(t) for t in timestamps]
        self.to_gray = to_gray
        self._next = 0

    def __len__(self) -> int:
        return len(self.pairs)

    def read(self) -> StereoFrame | None:
        if self._next >= len(self.pairs):
            return None
        i = self._next
        self._next += 1
        left_path, right_path = self.pairs[i]
        left = read_gray(left_path, field="left", to_gray=self.to_gray)
        right = read_gray(right_path, field="right", to_gray=self.to_gray)
        t = self.timestamps[i] if self.timestamps is not None else i / self.fps
        return StereoFrame(left=left, right=right, timestamp=t, index=i)


__all__ = [
    "BB2_FPS",
    "FrameSource",
    "ImagePairSource",
    "StereoFrame",
    "find_image_pairs",
    "read_gray",
]
