"""How a recording encodes a sample: marker results and other objects as JSON, camera images
as their spots above a floor, zlib or raw bytes.

JSON: :func:`pose_to_json` / :func:`pose_from_json` (a :class:`MarkerPose`, translation in mm),
:func:`plain_json` (dataclasses, NamedTuples, enums, numpy; NaN → null).

Images.  An IR marker image is almost all dark: the tracker (``navigation.vision.blobs``) looks only at
the pixels brighter than its threshold (30 gray levels by default) — every other pixel is set
to zero before anything else happens.  The ``spots`` codec therefore keeps the pixels brighter
than a *floor* (15 by default, half the tracker's threshold) exactly and stores them as a
sparse list, zlib-compressed; every other pixel replays as 0.  Re-tracking such a recording with
any blob threshold ≥ the floor sees the same thresholded image, so its output is bit-identical
to the live run's, at about 1.4 kB per 640×480 image instead of 307 kB.  ``zlib`` keeps the
whole image, losslessly (≈ 2.3× smaller: the sensor noise of the dark background does not
compress); ``raw`` is the format-1 layout, the bytes as they are.

A stored image is described in its sample record by a spec ``{"name", "dtype", "shape",
"codec", "nbytes"}`` (``"floor"`` and ``"count"`` — the number of stored pixels — for
``spots``); format-1 specs have no ``codec`` and are ``raw``.  ``spots`` payload:
``zlib(u32 gaps[count] | values[count])``, where the flat C-order index of the k-th stored pixel
is ``gaps[0] + … + gaps[k]`` and ``values`` has the image's dtype.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from navigation.markers.pose import MarkerPose, MarkerStatus
from planning.errors import InputError

#: The codecs a recording can use for its images.
CODECS = ("spots", "zlib", "raw")
#: Default floor of the ``spots`` codec [gray levels]: half the tracker's default threshold.
DEFAULT_FLOOR = 15
_GAP = np.dtype("<u4")


# --- JSON -----------------------------------------------------------------------------------


def plain_json(obj: Any) -> Any:
    """A JSON-able copy of ``obj`` (dataclasses, NamedTuples, enums, numpy; NaN → null)."""
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, enum.Enum):
        return plain_json(obj.value)
    if isinstance(obj, np.ndarray):
        return plain_json(obj.tolist())
    if isinstance(obj, np.generic):
        return plain_json(obj.item())
    if isinstance(obj, Mapping):
        return {str(k): plain_json(v) for k, v in obj.items()}
    if hasattr(obj, "_asdict"):
        return plain_json(obj._asdict())
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return plain_json({f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)})
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [plain_json(v) for v in obj]
    return str(obj)


def pose_to_json(pose: MarkerPose) -> dict[str, Any]:
    """A marker result as a ``sample`` record's ``markers`` entry (mm)."""
    T = None
    if pose.T_cam_marker is not None:
        T = np.array(pose.T_cam_marker, dtype=np.float64)
        T[:3, 3] *= 1000.0
        T = T.tolist()
    return {
        "name": pose.name,
        "status": MarkerStatus(pose.status).value,
        "T_cam_marker": T,
        "rms_mm": plain_json(float(pose.rms) * 1000.0),
        "leds_used": [int(i) for i in pose.leds_used],
        "timestamp": float(pose.timestamp),
    }


def pose_from_json(d: Mapping[str, Any]) -> MarkerPose:
    """Inverse of :func:`pose_to_json` (back to metres)."""
    T = d["T_cam_marker"]
    if T is not None:
        T = np.array(T, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"marker {d['name']!r}: T_cam_marker of shape {T.shape}")
        T[:3, 3] /= 1000.0
    rms = d.get("rms_mm")
    return MarkerPose(
        name=str(d["name"]),
        status=MarkerStatus(d["status"]),
        T_cam_marker=T,
        rms=float("nan") if rms is None else float(rms) / 1000.0,
        leds_used=tuple(int(i) for i in d.get("leds_used", ())),
        timestamp=float(d.get("timestamp", 0.0)),
    )


# --- images ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class ImageCodec:
    """How images are stored.

    Attributes:
        name: ``"spots"`` (pixels ``> floor`` kept exactly, the rest stored as 0), ``"zlib"``
            (lossless) or ``"raw"`` (uncompressed).
        floor: the ``spots`` floor [gray levels]; a tracker with a blob threshold ``≥ floor``
            re-analyses the stored images exactly as the live ones.
    """

    name: str = "spots"
    floor: int = DEFAULT_FLOOR

    def __post_init__(self) -> None:
        if self.name not in CODECS:
            raise InputError(field="image codec", value=self.name, expected=" | ".join(CODECS))
        if not (isinstance(self.floor, (int, np.integer)) and 0 <= self.floor < 255):
            raise InputError(
                field="spots floor", value=self.floor, expected="an integer 0..254 (gray level)"
            )

    @property
    def exact(self) -> bool:
        """True when every pixel replays as recorded (``zlib``, ``raw``)."""
        return self.name != "spots"

    def describe(self) -> dict[str, Any]:
        """The codec as stored in a recording's ``meta`` record."""
        return {"codec": self.name, "floor": int(self.floor) if self.name == "spots" else None}

    def encode(self, name: str, image: np.ndarray) -> tuple[dict[str, Any], bytes | memoryview]:
        """Encode one image.

        Args:
            name: the image's name in the record (``left``, ``right``).
            image: the image (any dtype; camera images are (H, W) uint8).

        Returns:
            ``(spec, payload)``: the JSON description and the stored bytes (see the module
            docstring).
        """
        a = np.ascontiguousarray(image)
        spec: dict[str, Any] = {
            "name": name,
            "dtype": str(a.dtype),
            "shape": list(a.shape),
            "codec": self.name,
        }
        if self.name == "raw":
            payload: bytes | memoryview = a.data.cast("B")
        elif self.name == "zlib":
            payload = zlib.compress(a.data, 1)
        else:
            flat = a.reshape(-1)
            idx = np.flatnonzero(flat > self.floor)
            gaps = np.diff(idx, prepend=0).astype(_GAP)
            payload = zlib.compress(gaps.tobytes() + flat[idx].tobytes(), 6)
            spec.update(floor=int(self.floor), count=len(idx))
        spec["nbytes"] = len(payload) if isinstance(payload, bytes) else payload.nbytes
        return spec, payload


def codec_of(meta: Mapping[str, Any]) -> ImageCodec | None:
    """The image codec a recording's ``meta`` record declares (format 1: ``raw``); ``None``
    for a recording without images."""
    if not meta.get("frames", False):
        return None
    images = meta.get("images") or {"codec": "raw"}
    floor = images.get("floor")
    return ImageCodec(str(images.get("codec")), DEFAULT_FLOOR if floor is None else int(floor))


def payload_size(spec: Mapping[str, Any]) -> int:
    """Bytes of the stored payload described by ``spec`` (format 1: the raw array size)."""
    if "nbytes" in spec:
        return int(spec["nbytes"])
    return int(np.prod([int(s) for s in spec["shape"]])) * np.dtype(spec["dtype"]).itemsize


def _inflate(payload: Any, size: int, what: str) -> bytes:
    """zlib-decompress exactly ``size`` bytes (a corrupted payload cannot inflate beyond it)."""
    d = zlib.decompressobj()
    out = d.decompress(payload, size)
    if len(out) != size or d.unconsumed_tail or not d.eof:
        raise ValueError(f"{what}: compressed data does not hold the expected {size} bytes")
    return out


def decode_image(spec: Mapping[str, Any], payload: Any) -> np.ndarray:
    """Decode one stored image.

    Args:
        spec: its description from the sample record (format 1: without ``codec``).
        payload: its stored bytes.

    Returns:
        The image; ``spots`` images have every pixel at or below the floor 0.

    Raises:
        ValueError: the payload does not match the spec (size, compressed data, indices).
    """
    dtype = np.dtype(spec["dtype"])
    shape = tuple(int(s) for s in spec["shape"])
    size = int(np.prod(shape))
    codec = spec.get("codec", "raw")
    what = f"image {spec.get('name')!r}"
    if codec == "raw":
        if len(payload) != size * dtype.itemsize:
            raise ValueError(f"{what}: {len(payload)} bytes for shape {shape} {dtype}")
        return np.frombuffer(payload, dtype, size).reshape(shape)
    if codec == "zlib":
        return np.frombuffer(_inflate(payload, size * dtype.itemsize, what), dtype).reshape(shape)
    if codec != "spots":
        raise ValueError(f"{what}: unknown codec {codec!r} (expected one of {CODECS})")
    count = int(spec["count"])
    raw = _inflate(payload, count * (_GAP.itemsize + dtype.itemsize), what)
    gaps = np.frombuffer(raw, _GAP, count)
    values = np.frombuffer(raw, dtype, count, count * _GAP.itemsize)
    idx = np.cumsum(gaps, dtype=np.int64)
    if count and (idx[-1] >= size or (count > 1 and not gaps[1:].all())):
        raise ValueError(f"{what}: stored pixel indices out of order or out of the image")
    image = np.zeros(size, dtype)
    image[idx] = values
    return image.reshape(shape)


__all__ = [
    "CODECS",
    "DEFAULT_FLOOR",
    "ImageCodec",
    "codec_of",
    "decode_image",
    "payload_size",
    "plain_json",
    "pose_from_json",
    "pose_to_json",
]
