"""Record a navigation session to a documented file format (replay: :mod:`navigation.tracking.replay`).

A recording keeps, for every tracked frame: its timestamps, optionally the stereo images, every
marker result with its status (:class:`navigation.markers.pose.MarkerPose`), the guidance
figures and, in robot mode, the robot state (both as generic JSON objects).  Replayed as a
frame source (``navigation.tracking.replay.RecordingFrameSource``) the tracker re-analyses the very same
images; replayed as a pose source (``RecordingPoseSource``) it gives back the recorded marker
results.

File format ``dentnav-recording`` version 2 (suffix ``.dnrec``; all integers little-endian)
-------------------------------------------------------------------------------------------

::

    file    := header record*
    header  := magic "DNAVREC\\0" (8 bytes) | u16 version (= 2) | u16 flags (= 0) | u32 reserved (= 0)
    record  := u32 json_len | u32 blob_len | u32 crc | json (json_len bytes, UTF-8) | blob (blob_len bytes)
    crc     := zlib.crc32 of (u32 json_len | u32 blob_len | json | blob)

``json`` is one JSON object with a ``"kind"`` and a ``"seq"`` (0, 1, 2 ... without gaps):

- ``"meta"`` (always the first record, ``seq`` 0): ``"format": "dentnav-recording"``,
  ``"version"``, ``"created"`` (ISO 8601 UTC), ``"frames"`` (true when stereo images are
  kept), ``"images"`` (``{"codec", "floor"}``, how they are stored:
  :mod:`navigation.tracking.record_codec`) and the caller's ``"info"`` object (rig, markers,
  plan... anything JSON).
- ``"sample"`` (one per tracked frame): ``"t"`` acquisition time [s], ``"wall"`` host clock
  when recorded [s since 1970], ``"index"`` frame index, ``"markers"`` = list of
  ``{"name", "status", "T_cam_marker" (4×4, translation in mm, or null), "rms_mm" (or null),
  "leds_used", "timestamp"}``, ``"guidance"`` and ``"robot"`` (JSON objects or null),
  ``"points_mm"`` (triangulated points, N×3, or null), ``"dropped"`` (records lost so far
  because the writer queue was full) and ``"blobs"`` = list of image specs ``{"name", "dtype",
  "shape", "codec", "nbytes", ...}`` describing the payloads laid end to end in ``blob``
  (``left`` and ``right``, uint8 H×W, when frames are kept).

File sizes at 48 Hz, 640×480, three markers (``benchmarks/bench_recording.py``): poses only
0.11 MB/s; with the images ``spots`` (the default, exact for the tracker) 0.24 MB/s, ``zlib``
(every pixel) 11–13 MB/s, ``raw`` 29.6 MB/s.  ``zlib`` costs ≈ 5 ms of CPU per image in the
writer thread: on a busy 2-core machine at 48 Hz it drops records (counted in ``dropped``).  Version 1 (the same layout, images always raw, specs without ``codec``) is still
read; a file of a later version is refused with :class:`planning.errors.RecordingError`.
- ``"end"`` (last record of a cleanly closed file): ``"records"`` (number of samples),
  ``"dropped"``.

Lengths are bounded (json ≤ 16 MiB, blob ≤ 256 MiB) so that a corrupted length field is
recognised as such.  While recording, data goes to ``FILE.partial``, renamed to ``FILE`` at
:meth:`Recorder.close`; after a crash ``FILE.partial`` replays up to its last good record.

Reading stops at the first record that is truncated, fails its CRC or does not decode: the
reader reports the last good record (``RecordingWarning``, or :class:`planning.errors.RecordingError`
with ``strict=True``) and the replay ends there.  A missing ``end`` record (the recorder did
not close) is reported the same way, after the last record.

Writing never blocks the tracking loop: :meth:`Recorder.record` only appends a reference to a
bounded queue (no lock, no thread wake-up); a background thread, polling every 5 ms, encodes,
checksums and writes.  When the queue is full the
record is dropped and counted (``dropped``) rather than stalling tracking.
"""

from __future__ import annotations

import collections
import contextlib
import datetime
import json
import os
import struct
import threading
import time
import zlib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from navigation.markers.pose import MarkerPose
from navigation.tracking.pose_source import PoseFrame
from navigation.tracking.record_codec import ImageCodec, plain_json, pose_from_json, pose_to_json
from navigation.vision.frames import StereoFrame
from planning.errors import FileAccessError, InputError

MAGIC = b"DNAVREC\x00"
VERSION = 2
#: Format versions this module's reader understands.
READABLE_VERSIONS = (1, 2)
FORMAT = "dentnav-recording"
FILE_HEADER = struct.Struct("<8sHHI")
RECORD_HEADER = struct.Struct("<III")
MAX_JSON = 16 * 1024 * 1024
MAX_BLOB = 256 * 1024 * 1024
PARTIAL_SUFFIX = ".partial"
#: The writer thread looks for queued records this often [s].
POLL_S = 0.005


class RecordingWarning(UserWarning):
    """A recording is truncated or corrupted; the replay stops at the last good record."""


# --- encoding ------------------------------------------------------------------------------


def _pack_record(doc: Mapping[str, Any], payloads: Iterable[bytes | memoryview] = ()) -> bytes:
    js = json.dumps(doc, allow_nan=False, separators=(",", ":")).encode("utf-8")
    blobs = [memoryview(b) for b in payloads]
    blob_len = sum(b.nbytes for b in blobs)
    lengths = struct.pack("<II", len(js), blob_len)
    crc = zlib.crc32(lengths)
    crc = zlib.crc32(js, crc)
    for b in blobs:
        crc = zlib.crc32(b, crc)
    return b"".join([lengths, struct.pack("<I", crc), js, *blobs])


# --- writing -------------------------------------------------------------------------------


class RecordingSummary(NamedTuple):
    """What :meth:`Recorder.close` wrote: ``records`` samples, ``dropped`` lost to a full queue,
    ``bytes`` file size, ``error`` the first write error (``None`` when all went well)."""

    path: Path
    records: int
    dropped: int
    bytes: int
    error: str | None


class Recorder:
    """Writes a recording from a background thread (see the module docstring for the format).

    Parameters
    ----------
    path: destination ``.dnrec`` file; refused when it exists unless ``overwrite``.
    frames: keep the stereo images.
    codec: how the images are stored (:class:`navigation.tracking.record_codec.ImageCodec` or
        its name): ``"spots"`` (default, ≈ 2.8 kB per 640×480 pair; pixels at or below the
        floor replay as 0, exact for a tracker whose threshold is ≥ the floor), ``"zlib"``
        (every pixel, ≈ 0.27 MB a pair) or ``"raw"`` (0.6 MB a pair).
    info: JSON-able description stored in the ``meta`` record (rig, marker set, plan...).
    queue_size: records that may wait for the writer; beyond that records are dropped.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        frames: bool = True,
        codec: ImageCodec | str = "spots",
        info: Mapping[str, Any] | None = None,
        queue_size: int = 64,
        overwrite: bool = False,
    ) -> None:
        if queue_size < 1:
            raise InputError(field="queue_size", value=queue_size, expected="≥ 1")
        self.path = Path(path)
        self.partial_path = self.path.with_name(self.path.name + PARTIAL_SUFFIX)
        self.frames = bool(frames)
        self.codec = codec if isinstance(codec, ImageCodec) else ImageCodec(str(codec))
        if self.path.exists() and not overwrite:
            raise FileAccessError(
                field="recording", value=str(self.path), expected="a path that does not exist yet"
            )
        if self.partial_path.exists() and not overwrite:
            raise FileAccessError(
                field="recording",
                value=str(self.partial_path),
                expected="no leftover .partial file (a crashed recording? replay or remove it)",
            )
        if not self.path.parent.is_dir():
            raise FileAccessError(
                field="recording", value=str(self.path), expected="a path in an existing directory"
            )
        try:
            fd = os.open(self.partial_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        except OSError as exc:
            raise FileAccessError(f"cannot write {self.partial_path}: {exc.strerror}") from None
        self._fh = os.fdopen(fd, "wb", buffering=1 << 20)
        meta = {
            "kind": "meta",
            "seq": 0,
            "format": FORMAT,
            "version": VERSION,
            "created": datetime.datetime.now(datetime.timezone.utc).isoformat(),
            "frames": self.frames,
            "images": self.codec.describe() if self.frames else None,
            "info": plain_json(dict(info or {})),
        }
        try:
            self._fh.write(FILE_HEADER.pack(MAGIC, VERSION, 0, 0))
            self._fh.write(_pack_record(meta))
            self._fh.flush()
        except OSError as exc:
            self._fh.close()
            raise FileAccessError(f"cannot write {self.partial_path}: {exc.strerror}") from None
        # a plain deque (append/popleft are atomic) polled by the writer: record() signals
        # nobody, so the tracking thread never pays a thread wake-up
        self._queue: collections.deque[tuple] = collections.deque()
        self.queue_size = int(queue_size)
        self._stop = threading.Event()
        self._seq = 0
        self._written = 0
        self.dropped = 0
        self.error: str | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="dentnav-recorder", daemon=True)
        self._thread.start()

    # -- producer side (tracking loop): cheap, never blocks --------------------------------

    def record(
        self,
        timestamp: float,
        markers: Mapping[str, MarkerPose] | Iterable[MarkerPose],
        *,
        frame: StereoFrame | None = None,
        index: int | None = None,
        guidance: Any = None,
        robot: Any = None,
        points: Any = None,
    ) -> bool:
        """Queue one sample; returns ``False`` when it was dropped (queue full or closed).

        ``timestamp`` [s]; ``markers`` the marker results; ``points`` triangulated points [m]
        (N×3) or ``None``; ``guidance`` / ``robot`` any JSON-able object (dataclass,
        NamedTuple, dict).  Arrays are kept by reference until written: do not modify them.
        """
        if self._closed or self.error is not None:
            return False
        poses = list(markers.values()) if isinstance(markers, Mapping) else list(markers)
        item = (
            float(timestamp),
            time.time(),
            index,
            poses,
            frame if self.frames else None,
            guidance,
            robot,
            points,
            self.dropped,
        )
        if len(self._queue) >= self.queue_size:
            self.dropped += 1
            return False
        self._queue.append(item)
        return True

    def record_pose_frame(self, pf: PoseFrame, *, guidance: Any = None, robot: Any = None) -> bool:
        """Queue a :class:`PoseFrame` (its frame and triangulated points when it has them)."""
        points = getattr(pf.extra, "points", None)
        return self.record(
            pf.timestamp,
            pf.poses,
            frame=pf.frame,
            index=pf.index,
            guidance=guidance,
            robot=robot,
            points=points,
        )

    @property
    def records(self) -> int:
        """Samples written so far."""
        return self._written

    # -- consumer side (background thread) ----------------------------------------------

    def _encode(self, item: tuple) -> bytes:
        t, wall, index, poses, frame, guidance, robot, points, dropped = item
        self._seq += 1
        payloads: list[bytes | memoryview] = []
        blobs: list[dict[str, Any]] = []
        if frame is not None:
            for name in ("left", "right"):
                spec, payload = self.codec.encode(name, np.asarray(getattr(frame, name)))
                payloads.append(payload)
                blobs.append(spec)
            if index is None:
                index = int(getattr(frame, "index", 0))
        pts = None
        if points is not None:
            pts = (np.asarray(points, dtype=np.float64).reshape(-1, 3) * 1000.0).tolist()
        doc = {
            "kind": "sample",
            "seq": self._seq,
            "t": t,
            "wall": wall,
            "index": None if index is None else int(index),
            "markers": [pose_to_json(p) for p in poses],
            "guidance": plain_json(guidance),
            "robot": plain_json(robot),
            "points_mm": plain_json(pts),
            "dropped": dropped,
            "blobs": blobs,
        }
        return _pack_record(doc, payloads)

    def _run(self) -> None:
        while True:
            stopping = self._stop.is_set()
            while self._queue:
                item = self._queue.popleft()
                if self.error is not None:
                    continue
                try:
                    self._fh.write(self._encode(item))
                    self._written += 1
                except (OSError, TypeError, ValueError) as exc:
                    self.error = f"{type(exc).__name__}: {exc}"
            if stopping:
                return
            self._stop.wait(POLL_S)

    # -- closing ------------------------------------------------------------------------

    def close(self) -> RecordingSummary:
        """Write what is queued and the ``end`` record, then rename ``FILE.partial`` → ``FILE``."""
        if not self._closed:
            self._closed = True
            self._stop.set()
            self._thread.join()
            try:
                if self.error is None:
                    end = {
                        "kind": "end",
                        "seq": self._seq + 1,
                        "records": self._written,
                        "dropped": self.dropped,
                    }
                    self._fh.write(_pack_record(end))
                self._fh.flush()
                os.fsync(self._fh.fileno())
                self._fh.close()
                os.replace(self.partial_path, self.path)
            except OSError as exc:
                self.error = self.error or f"{type(exc).__name__}: {exc}"
                with contextlib.suppress(OSError):
                    self._fh.close()
        path = self.path if self.path.exists() else self.partial_path
        size = path.stat().st_size if path.exists() else 0
        return RecordingSummary(path, self._written, self.dropped, size, self.error)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = [
    "FILE_HEADER",
    "FORMAT",
    "MAGIC",
    "MAX_BLOB",
    "MAX_JSON",
    "READABLE_VERSIONS",
    "RECORD_HEADER",
    "VERSION",
    "Recorder",
    "RecordingSummary",
    "RecordingWarning",
    "pose_from_json",
    "pose_to_json",
]
