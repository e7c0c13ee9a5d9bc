"""A stereo pair from OpenCV ``VideoCapture``: two cameras, or two video files.

The tracker wants synchronised 8-bit monochrome pairs (paper III.B: the Bumblebee2 delivers
640×480 mono).  :class:`VideoStereoSource` reads one image from each capture per
:meth:`~VideoStereoSource.read` and converts it to ``uint8`` mono (BGR/BGRA → gray with
``cv2.cvtColor``; 16-bit → the high byte).  With two cameras both are ``grab()``-ed before
either is ``retrieve()``-d, which keeps the skew between them to the grab time (OpenCV's
advice for multi-camera capture); only hardware-triggered cameras are truly synchronous.

Timestamps: for files ``index / fps`` [s] (the file's frame rate, or ``fps=``), so a replay is
deterministic; for cameras the host's monotonic clock at the grab [s].

Errors: a missing file or a camera that cannot be opened → :class:`planning.errors.DeviceError`
(:class:`~planning.errors.FileAccessError` for a missing file); two sources of different
frame size → :class:`~planning.errors.ShapeError` at open; two files of different length →
:class:`~planning.errors.FileFormatError` when the shorter one ends.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from navigation.vision.frames import FrameSource, StereoFrame
from planning.errors import DeviceError, FileAccessError, FileFormatError, InputError, ShapeError

Spec = int | str | os.PathLike[str]


def _is_device(spec: Spec) -> bool:
    if isinstance(spec, bool):
        return False
    if isinstance(spec, int):
        return True
    text = os.fspath(spec)
    return text.isdigit() or text.startswith("/dev/")


def to_mono8(image: np.ndarray) -> np.ndarray:
    """An OpenCV frame as a (H, W) ``uint8`` image (gray conversion, 16-bit → high byte)."""
    if image.ndim == 3:
        if image.shape[2] == 1:
            image = image[:, :, 0]
        else:
            code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
            image = cv2.cvtColor(image, code)
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise ShapeError(
            field="video frame", value=f"dtype {image.dtype}", expected="8- or 16-bit images"
        )
    return np.ascontiguousarray(image)


def _open(spec: Spec, side: str, api: int) -> tuple[cv2.VideoCapture, bool, str]:
    if _is_device(spec):
        text = os.fspath(spec) if not isinstance(spec, int) else str(spec)
        target: Any = int(text) if text.isdigit() else text
        cap = cv2.VideoCapture(target, api)
        if not cap.isOpened():
            cap.release()
            where = f"/dev/video{target}" if isinstance(target, int) else target
            raise DeviceError(
                f"{side} camera {text!r} cannot be opened ({where}: not connected, busy, or no "
                "permission — on Linux, is the user in the 'video' group?)"
            )
        return cap, True, text
    path = Path(spec)
    if not path.is_file():
        raise FileAccessError(field=side, value=str(path), expected="an existing video file")
    cap = cv2.VideoCapture(str(path), api)
    if not cap.isOpened():
        cap.release()
        raise FileFormatError("cannot decode this video (unknown codec or not a video)", path=path)
    return cap, False, str(path)


class VideoStereoSource(FrameSource):
    """Stereo frames from two ``cv2.VideoCapture`` sources.

    Parameters
    ----------
    left, right: a camera index (``0``), a device path (``/dev/video0``) or a video file.
    fps: frame rate for file timestamps [Hz]; default the left file's own rate (or 30).
    size: requested ``(width, height)`` for cameras [px] (ignored for files).
    api: OpenCV capture backend (``cv2.CAP_ANY`` by default, e.g. ``cv2.CAP_V4L2``).
    """

    def __init__(
        self,
        left: Spec,
        right: Spec,
        *,
        fps: float | None = None,
        size: tuple[int, int] | None = None,
        api: int = cv2.CAP_ANY,
    ) -> None:
        if fps is not None and not (math.isfinite(fps) and fps > 0):
            raise InputError(field="fps", value=fps, expected="a positive frame rate [Hz]")
        self._caps: list[cv2.VideoCapture] = []
        try:
            capL, devL, self.left_name = _open(left, "left", api)
            self._caps.append(capL)
            capR, devR, self.right_name = _open(right, "right", api)
            self._caps.append(capR)
            if devL != devR:
                raise InputError(
                    field="right",
                    value=self.right_name,
                    expected="the same kind of source as the left one (two cameras or two files)",
                )
            self.live = devL
            if self.live and size is not None:
                for cap in self._caps:
                    cap.set(cv2.CAP_PROP_FRAME_WIDTH, int(size[0]))
                    cap.set(cv2.CAP_PROP_FRAME_HEIGHT, int(size[1]))
            sizes = [
                (int(c.get(cv2.CAP_PROP_FRAME_WIDTH)), int(c.get(cv2.CAP_PROP_FRAME_HEIGHT)))
                for c in self._caps
            ]
            if sizes[0] != sizes[1]:
                raise ShapeError(
                    field="right",
                    value=f"{sizes[1][0]}×{sizes[1][1]} px ({self.right_name})",
                    expected=f"the left frame size {sizes[0][0]}×{sizes[0][1]} px "
                    f"({self.left_name})",
                )
            self.image_size: tuple[int, int] = sizes[0]
        except BaseException:
            self.close()
            raise
        file_fps = float(capL.get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = float(fps) if fps is not None else (file_fps if file_fps > 0 else 30.0)
        counts = [int(c.get(cv2.CAP_PROP_FRAME_COUNT) or 0) for c in self._caps]
        #: frame counts the containers announce (0 = unknown / live); checked only at the end.
        self.frame_counts: tuple[int, int] = (counts[0], counts[1])
        self._index = 0
        self._ended = False

    def read(self) -> StereoFrame | None:
        if self._ended or not self._caps:
            return None
        capL, capR = self._caps
        t = time.monotonic()
        okL = capL.grab()
        okR = capR.grab()
        if not okL and not okR:
            self._ended = True
            return None
        if okL != okR:
            self._ended = True
            short, other = ("left", "right") if not okL else ("right", "left")
            name = self.left_name if short == "left" else self.right_name
            raise FileFormatError(
                f"{short} video ended after {self._index} frames while the {other} one has more: "
                "the two videos differ in length",
                path=name,
            )
        okL, imgL = capL.retrieve()
        okR, imgR = capR.retrieve()
        if not (okL and okR):
            self._ended = True
            raise DeviceError(f"frame {self._index} could not be decoded ({self.left_name})")
        left, right = to_mono8(imgL), to_mono8(imgR)
        if left.shape != right.shape:
            raise ShapeError(
                field="right",
                value=f"frame {self._index} of shape {right.shape}",
                expected=f"the left shape {left.shape}",
            )
        timestamp = t if self.live else self._index / self.fps
        frame = StereoFrame(left, right, timestamp, self._index)
        self._index += 1
        return frame

    def close(self) -> None:
        for cap in self._caps:
            cap.release()
        self._caps = []


__all__ = ["VideoStereoSource", "to_mono8"]
