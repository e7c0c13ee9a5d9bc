"""Replay a session recording: read it back, as a frame source or as a pose source.

The file format (``dentnav-recording`` v2, v1 still read) is specified in :mod:`navigation.tracking.recording`.
:class:`RecordingReader` iterates the samples and stops at the first record that is truncated,
fails its CRC32 or does not decode, reporting the last good record (a
:class:`~navigation.tracking.recording.RecordingWarning`, or :class:`planning.errors.RecordingError`
with ``strict=True``); the replay ends there.  Replayed as a frame source
(:class:`RecordingFrameSource`) the tracker re-analyses exactly the recorded images — the same
input gives the same output, bit for bit; replayed as a pose source
(:class:`RecordingPoseSource`) it gives back the recorded marker results.
"""

from __future__ import annotations

import json
import os
import warnings
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from navigation.markers.pose import MarkerPose
from navigation.tracking.pose_source import PoseFrame, PoseSource
from navigation.tracking.record_codec import ImageCodec, codec_of, decode_image, payload_size
from navigation.tracking.recording import (
    FILE_HEADER,
    MAGIC,
    MAX_BLOB,
    MAX_JSON,
    READABLE_VERSIONS,
    RECORD_HEADER,
    VERSION,
    RecordingWarning,
    pose_from_json,
)
from navigation.vision.frames import FrameSource, StereoFrame
from planning.errors import FileAccessError, InputError, RecordingError


class Record(NamedTuple):
    """One decoded sample: ``seq``, acquisition ``timestamp`` [s], frame ``index``, marker
    results, the stereo ``frame`` (or ``None``), the raw JSON ``data`` and its byte ``offset``."""

    seq: int
    timestamp: float
    index: int
    markers: dict[str, MarkerPose]
    frame: StereoFrame | None
    data: dict[str, Any]
    offset: int


class RecordingReader:
    """Iterates the samples of a recording; stops at the first bad record.

    After iteration, :attr:`problem` describes what stopped it (``None`` for a complete,
    cleanly closed file), :attr:`last_good` is the ``seq`` of the last good record and
    :attr:`complete` tells whether the ``end`` record was reached.  With ``strict`` a problem
    raises :class:`planning.errors.RecordingError`; otherwise it is reported once as a
    :class:`RecordingWarning`.  A file that is not a recording at all (bad header or ``meta``
    record) always raises.
    """

    def __init__(self, path: str | os.PathLike[str], *, strict: bool = False) -> None:
        self.path = Path(path)
        self.strict = strict
        if not self.path.is_file():
            raise FileAccessError(
                field="recording", value=str(self.path), expected="an existing recording file"
            )
        self.problem: str | None = None
        self.complete = False
        self.last_good: int | None = None
        self.end: dict[str, Any] | None = None
        with self.path.open("rb") as fh:
            head = fh.read(FILE_HEADER.size)
            if len(head) < FILE_HEADER.size or head[:8] != MAGIC:
                raise RecordingError(
                    f"not a dentnav recording (expected the magic {MAGIC!r} at byte 0)",
                    path=self.path,
                )
            _, version, _, _ = FILE_HEADER.unpack(head)
            if version not in READABLE_VERSIONS:
                raise RecordingError(
                    f"format version {version}; this dentnav reads versions "
                    f"{READABLE_VERSIONS[0]} to {VERSION} (written by a newer dentnav? upgrade it)",
                    path=self.path,
                )
            self.version = int(version)
            rec = self._read_record(fh)
            if isinstance(rec, str) or rec[0].get("kind") != "meta":
                why = rec if isinstance(rec, str) else f"first record is {rec[0].get('kind')!r}"
                raise RecordingError(
                    f"unreadable meta record at byte {FILE_HEADER.size} ({why})",
                    path=self.path,
                    last_good=None,
                    offset=FILE_HEADER.size,
                )
            self.meta: dict[str, Any] = rec[0]
            self.last_good = 0
            self._data_offset = fh.tell()
            try:
                self.image_codec: ImageCodec | None = codec_of(self.meta)
            except (AttributeError, TypeError, ValueError) as exc:
                raise RecordingError(
                    f"meta record: unreadable image codec ({exc})", path=self.path
                ) from None

    @property
    def has_frames(self) -> bool:
        """True when the samples carry stereo images."""
        return bool(self.meta.get("frames", False))

    def first_sample(self) -> Record | None:
        """The first sample, read on its own (``None`` when there is none or it is bad; the
        iteration reports that)."""
        with self.path.open("rb") as fh:
            fh.seek(self._data_offset)
            offset = fh.tell()
            rec = self._read_record(fh)
        if isinstance(rec, str) or rec[0].get("kind") != "sample":
            return None
        try:
            return self._decode(rec[0], rec[1], offset)
        except (KeyError, ValueError, TypeError, InputError):
            return None

    @staticmethod
    def _read_record(fh: Any) -> tuple[dict[str, Any], bytearray] | str:
        """Next ``(json, blob)`` from ``fh``, or a string saying why it cannot be read."""
        head = fh.read(RECORD_HEADER.size)
        if not head:
            return "end of file"
        if len(head) < RECORD_HEADER.size:
            return f"truncated record header ({len(head)} of {RECORD_HEADER.size} bytes)"
        json_len, blob_len, crc = RECORD_HEADER.unpack(head)
        if json_len > MAX_JSON or blob_len > MAX_BLOB or json_len == 0:
            return f"corrupted record lengths (json {json_len} B, blob {blob_len} B)"
        js = fh.read(json_len)
        blob = bytearray(blob_len)
        got = fh.readinto(blob) if blob_len else 0
        if len(js) < json_len or got < blob_len:
            return f"truncated record ({len(js) + got} of {json_len + blob_len} bytes after the header)"
        check = zlib.crc32(blob, zlib.crc32(js, zlib.crc32(head[:8])))
        if check != crc:
            return f"CRC mismatch (stored {crc:08x}, computed {check:08x})"
        try:
            doc = json.loads(js.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            return f"undecodable JSON ({exc})"
        if not isinstance(doc, dict):
            return "record JSON is not an object"
        return doc, blob

    def _report(self, offset: int, why: str) -> None:
        last = self.last_good
        self.problem = (
            f"{self.path}: {why} at byte {offset}; replay stops after the last good record "
            f"(seq {last})"
        )
        if self.strict:
            raise RecordingError(
                f"{why} at byte {offset}; last good record is seq {last}",
                path=self.path,
                last_good=last,
                offset=offset,
            )
        warnings.warn(self.problem, RecordingWarning, stacklevel=3)

    @staticmethod
    def _decode(doc: dict[str, Any], blob: bytearray, offset: int) -> Record:
        arrays: dict[str, np.ndarray] = {}
        view = memoryview(blob)
        pos = 0
        for spec in doc.get("blobs", []):
            n = payload_size(spec)
            if n < 0 or pos + n > len(blob):
                raise ValueError(f"blob {spec['name']!r} runs past the record")
            arrays[spec["name"]] = decode_image(spec, view[pos : pos + n])
            pos += n
        if pos != len(blob):
            raise ValueError(f"{len(blob) - pos} unexplained blob bytes")
        t = float(doc["t"])
        index = int(doc["index"]) if doc.get("index") is not None else int(doc["seq"]) - 1
        frame = None
        if "left" in arrays and "right" in arrays:
            frame = StereoFrame(arrays["left"], arrays["right"], t, index)
        markers = {p.name: p for p in (pose_from_json(m) for m in doc["markers"])}
        return Record(int(doc["seq"]), t, index, markers, frame, doc, offset)

    def __iter__(self) -> Iterator[Record]:
        self.problem = None
        self.complete = False
        self.last_good = 0
        with self.path.open("rb") as fh:
            fh.seek(self._data_offset)
            while True:
                offset = fh.tell()
                rec = self._read_record(fh)
                if isinstance(rec, str):
                    if rec == "end of file":
                        rec = (
                            "no end record (the recorder was not closed: crash or still recording)"
                        )
                    self._report(offset, rec)
                    return
                doc, blob = rec
                kind = doc.get("kind")
                if doc.get("seq") != self.last_good + 1:
                    self._report(offset, f"record seq {doc.get('seq')!r} out of order")
                    return
                if kind == "end":
                    self.complete = True
                    self.end = doc
                    self.last_good = int(doc["seq"])
                    return
                if kind != "sample":
                    self._report(offset, f"unknown record kind {kind!r}")
                    return
                try:
                    record = self._decode(doc, blob, offset)
                except (KeyError, ValueError, TypeError, InputError) as exc:
                    self._report(offset, f"undecodable sample ({type(exc).__name__}: {exc})")
                    return
                self.last_good = record.seq
                yield record


def read_recording(path: str | os.PathLike[str], *, strict: bool = False) -> list[Record]:
    """All good samples of a recording (see :class:`RecordingReader`)."""
    return list(RecordingReader(path, strict=strict))


# --- replay sources --------------------------------------------------------------------------


class RecordingFrameSource(FrameSource):
    """The stereo frames of a recording made with ``frames=True``, in order.

    Images stored with the ``spots`` codec replay with every pixel at or below
    :attr:`floor` set to 0: a tracker whose blob threshold is ≥ :attr:`floor` sees exactly the
    live images (see :mod:`navigation.tracking.record_codec`).
    """

    def __init__(self, path: str | os.PathLike[str], *, strict: bool = False) -> None:
        self.reader = RecordingReader(path, strict=strict)
        if not self.reader.has_frames:
            raise InputError(
                field="recording",
                value=str(path),
                expected="a recording made with stereo frames (replay it as a pose source)",
            )
        self._it: Iterator[Record] | None = iter(self.reader)

    @property
    def floor(self) -> int | None:
        """Gray level at or below which the stored pixels are 0 (``None``: exact images)."""
        codec = self.reader.image_codec
        return None if codec is None or codec.exact else int(codec.floor)

    def read(self) -> StereoFrame | None:
        while self._it is not None:
            rec = next(self._it, None)
            if rec is None:
                self._it = None
                break
            if rec.frame is not None:
                return rec.frame
        return None

    def close(self) -> None:
        if self._it is not None:
            close = getattr(self._it, "close", None)
            if close is not None:
                close()
            self._it = None


class RecordingPoseSource(PoseSource):
    """The recorded marker results, exactly as tracked; ``extra`` holds the record's JSON
    (``guidance``, ``robot``, ``points_mm``...)."""

    def __init__(self, path: str | os.PathLike[str], *, strict: bool = False) -> None:
        self.reader = RecordingReader(path, strict=strict)
        self._it: Iterator[Record] | None = iter(self.reader)

    def read(self) -> PoseFrame | None:
        if self._it is None:
            return None
        rec = next(self._it, None)
        if rec is None:
            self._it = None
            return None
        return PoseFrame(rec.timestamp, rec.markers, rec.index, rec.frame, rec.data)

    def close(self) -> None:
        if self._it is not None:
            close = getattr(self._it, "close", None)
            if close is not None:
                close()
            self._it = None


__all__ = [
    "Record",
    "RecordingFrameSource",
    "RecordingPoseSource",
    "RecordingReader",
    "read_recording",
]
