"""Writing a navigation session as numbered PNG frames and a video.

:class:`FrameWriter` writes ``<prefix>_000000.png``, ``<prefix>_000001.png``… atomically
(each through :func:`planning.atomic.atomic_write_bytes`) and, optionally, a video with
OpenCV's ``VideoWriter`` (``.avi`` → Motion-JPEG, ``.mp4`` → MPEG-4 part 2, both available
in opencv-python-headless).  The video is written to a hidden partial file and renamed into
place by :meth:`FrameWriter.close`, so an interrupted session leaves no half-written video;
leaving the ``with`` block on an exception discards it.

:func:`render_session` drives a :class:`~navigation.display.render.Dashboard` over a
sequence of states into a writer and reports the time per frame.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterable
from pathlib import Path
from types import TracebackType
from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import NDArray

from navigation.display.render import Dashboard, encode_png
from navigation.display.scene import DisplayState
from planning.atomic import atomic_write_bytes
from planning.errors import FileAccessError, InputError

CODECS = {".avi": "MJPG", ".mp4": "mp4v"}


def _writable_dir(directory: Path) -> Path:
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FileAccessError(
            field="output directory", value=str(directory), expected=f"creatable ({exc.strerror})"
        ) from None
    if not directory.is_dir():
        raise FileAccessError(
            field="output directory", value=str(directory), expected="a directory"
        )
    if not os.access(directory, os.W_OK | os.X_OK):
        raise FileAccessError(
            field="output directory", value=str(directory), expected="a writable directory"
        )
    return directory


class WrittenFrames(NamedTuple):
    """What a writer produced: number of frames, the PNG paths, the video path (or None)."""

    frames: int
    pngs: tuple[Path, ...]
    video: Path | None


class FrameWriter:
    """Numbered PNG frames and an optional video in ``directory`` (created if missing).

    Parameters
    ----------
    directory: output directory; not writable → :class:`FileAccessError`.
    prefix: file-name prefix of the frames.
    fps: video frame rate [1/s].
    video: video file name in ``directory`` (``.avi`` or ``.mp4``), or ``None``.
    png: write the PNG frames (False: video only).
    compression: PNG compression level 0–9 (1: fast).
    """

    def __init__(
        self,
        directory: str | os.PathLike[str],
        *,
        prefix: str = "frame",
        fps: float = 10.0,
        video: str | None = "guidance.avi",
        png: bool = True,
        compression: int = 1,
    ) -> None:
        if not (np.isfinite(fps) and 0.5 <= fps <= 240):
            raise InputError(field="fps", value=fps, expected="0.5–240 frames per second")
        if not prefix or "/" in prefix or prefix.startswith("."):
            raise InputError(field="prefix", value=prefix, expected="a plain file-name prefix")
        if video is not None and (Path(video).suffix.lower() not in CODECS or "/" in video):
            raise InputError(
                field="video", value=video, expected="a file name ending in .avi or .mp4"
            )
        if not (png or video):
            raise InputError(field="png/video", value=(png, video), expected="PNGs or a video")
        if not (isinstance(compression, int) and 0 <= compression <= 9):
            raise InputError(field="compression", value=compression, expected="0–9")
        self.directory = _writable_dir(Path(directory))
        self.prefix, self.fps, self.png, self.compression = prefix, float(fps), png, compression
        self.video_path = None if video is None else self.directory / video
        self._partial: Path | None = None
        self._vw: cv2.VideoWriter | None = None
        self._size: tuple[int, int] | None = None
        self._pngs: list[Path] = []
        self.frames = 0
        self.closed = False

    def _open_video(self, width: int, height: int) -> None:
        assert self.video_path is not None
        suffix = self.video_path.suffix.lower()
        self._partial = self.video_path.with_name(f".{self.video_path.stem}.partial{suffix}")
        fourcc = cv2.VideoWriter_fourcc(*CODECS[suffix])
        self._vw = cv2.VideoWriter(str(self._partial), fourcc, self.fps, (width, height))
        if not self._vw.isOpened():
            self._vw = None
            raise FileAccessError(
                field="video", value=str(self.video_path), expected="a video OpenCV can write"
            )

    def write(self, rgba: NDArray[np.uint8]) -> Path | None:
        """Append one frame (RGBA or RGB uint8, the first frame fixes the size); returns the
        PNG path (``None`` when PNGs are off)."""
        if self.closed:
            raise InputError(field="writer", value="closed", expected="an open FrameWriter")
        img = np.asarray(rgba)
        if img.ndim != 3 or img.shape[2] not in (3, 4) or img.dtype != np.uint8:
            raise InputError(
                field="frame", value=f"shape {img.shape}, {img.dtype}", expected="(H, W, 3|4) uint8"
            )
        size = (img.shape[1], img.shape[0])
        if self._size is None:
            self._size = size
            if self.video_path is not None:
                self._open_video(*size)
        elif size != self._size:
            raise InputError(
                field=f"frame {self.frames} size", value=size, expected=f"{self._size} like frame 0"
            )
        path = None
        if self.png:
            path = self.directory / f"{self.prefix}_{self.frames:06d}.png"
            atomic_write_bytes(path, encode_png(img, self.compression))
            self._pngs.append(path)
        if self._vw is not None:
            code = cv2.COLOR_RGBA2BGR if img.shape[2] == 4 else cv2.COLOR_RGB2BGR
            self._vw.write(cv2.cvtColor(img, code))
        self.frames += 1
        return path

    def close(self) -> WrittenFrames:
        """Finish the video (rename it into place) and return what was written."""
        if self.closed:
            return WrittenFrames(self.frames, tuple(self._pngs), self._final_video())
        self.closed = True
        if self._vw is not None:
            self._vw.release()
            self._vw = None
            assert self._partial is not None and self.video_path is not None
            if not self._partial.is_file() or self._partial.stat().st_size == 0:
                raise FileAccessError(
                    field="video",
                    value=str(self.video_path),
                    expected="frames written (disk full?)",
                )
            try:
                os.replace(self._partial, self.video_path)
            except OSError as exc:
                raise FileAccessError(f"cannot write {self.video_path}: {exc.strerror}") from None
        return WrittenFrames(self.frames, tuple(self._pngs), self._final_video())

    def _final_video(self) -> Path | None:
        return self.video_path if self.video_path is not None and self.frames else None

    def abort(self) -> None:
        """Stop and delete the partial video (the PNGs written so far stay)."""
        self.closed = True
        if self._vw is not None:
            self._vw.release()
            self._vw = None
        if self._partial is not None:
            with contextlib.suppress(OSError):
                self._partial.unlink()

    def __enter__(self) -> FrameWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


class SessionRender(NamedTuple):
    """Result of :func:`render_session`: the written frames and the mean time per frame
    [s] for update + render (``render_s``) and including encoding and writing (``total_s``)."""

    written: WrittenFrames
    render_s: float
    total_s: float


def render_session(
    dashboard: Dashboard, states: Iterable[DisplayState], writer: FrameWriter
) -> SessionRender:
    """Render every state into ``writer`` (closed at the end) and time it."""
    n, t_render, t_total = 0, 0.0, 0.0
    with writer:
        for state in states:
            t0 = time.perf_counter()
            dashboard.update(state)
            frame = dashboard.render(copy=False)
            t1 = time.perf_counter()
            writer.write(frame)
            t2 = time.perf_counter()
            n, t_render, t_total = n + 1, t_render + (t1 - t0), t_total + (t2 - t0)
    written = writer.close()
    return SessionRender(written, t_render / max(n, 1), t_total / max(n, 1))
