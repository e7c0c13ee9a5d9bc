"""Weights file of the recognizer: save with a version/metadata header, load with clear errors.

A weights file is a ``torch.save`` of one dict (loaded back with ``weights_only=True``, so a file
can never run code)::

    {"format": "dentnav-neural-recognizer", "model_version": 1,
     "model_config": {...},            # ModelConfig: n_markers, n_slots, hidden, layers
     "markers": [{"name", "leds", "normal"}, ...],   # the classes, LEDs in metres
     "metadata": {...},                # training seed, epochs, samples, validation figures...
     "state_dict": {...}}

:func:`load_weights` raises :class:`planning.errors.ModelFileError` when the file is missing,
is not a torch file or is truncated (corrupt), lacks a field, or was written by another model
version (then the network would silently compute garbage).  The package ships one file,
``navigation/neural/weights/recognizer.pt``, made by ``dentnav train recognizer``.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from navigation.neural._torch import require_torch
from planning.atomic import atomic_write_bytes
from planning.errors import ModelFileError

FORMAT = "dentnav-neural-recognizer"
#: Bump when the network, its inputs or the label layout change; old files are then refused.
MODEL_VERSION = 1


class StoredMarker(NamedTuple):
    """A class of the network: marker name, LEDs (N, 3) [m] in the marker frame, LED normal
    (None = omnidirectional).  Duck-compatible with ``navigation.markers.geometry.MarkerGeometry``."""

    name: str
    leds: np.ndarray
    normal: np.ndarray | None


def default_weights_path() -> Path:
    """The weights shipped in the package."""
    return Path(__file__).resolve().parent / "weights" / "recognizer.pt"


def _marker_record(m: Any) -> dict:
    normal = None if m.normal is None else [float(v) for v in np.asarray(m.normal).reshape(3)]
    return {
        "name": str(m.name),
        "leds": np.asarray(m.leds, dtype=np.float64).reshape(-1, 3).tolist(),
        "normal": normal,
    }


def plain(obj: Any) -> Any:
    """``obj`` with numpy scalars/arrays turned into Python numbers/lists (recursively), so that
    the file loads with ``weights_only=True``."""
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def save_weights(path: str | Path, model, markers: Sequence, metadata: dict) -> Path:
    """Write ``model`` (a :class:`RecognizerNet`) with its classes and ``metadata`` atomically."""
    torch = require_torch()
    blob = {
        "format": FORMAT,
        "model_version": MODEL_VERSION,
        "model_config": model.config.to_dict(),
        "markers": [_marker_record(m) for m in markers],
        "metadata": plain(metadata),
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
    }
    buf = io.BytesIO()
    torch.save(blob, buf)
    return atomic_write_bytes(path, buf.getvalue())


class LoadedWeights(NamedTuple):
    model: Any  #: RecognizerNet in eval mode
    markers: list[StoredMarker]
    metadata: dict
    path: Path


def load_weights(path: str | Path | None = None) -> LoadedWeights:
    """Load a weights file (default: the shipped one).  Raises :class:`ModelFileError`."""
    torch = require_torch()
    from navigation.neural.model import ModelConfig, RecognizerNet

    path = Path(path) if path is not None else default_weights_path()
    if not path.is_file():
        raise ModelFileError(
            "weights file missing; make one with `dentnav train recognizer --out FILE`",
            path=path,
        )
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types on corrupt input
        raise ModelFileError(
            f"corrupt weights file, not a readable torch file ({type(exc).__name__})", path=path
        ) from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        got = blob.get("format") if isinstance(blob, dict) else type(blob).__name__
        raise ModelFileError(path=path, field="format", value=got, expected=repr(FORMAT))
    version = blob.get("model_version")
    if version != MODEL_VERSION:
        raise ModelFileError(
            "written by another model version; retrain with `dentnav train recognizer`",
            path=path,
            field="model_version",
            value=version,
            expected=str(MODEL_VERSION),
        )
    for key in ("model_config", "markers", "metadata", "state_dict"):
        if key not in blob:
            raise ModelFileError(path=path, field=key, value="absent", expected="present")
    try:
        config = ModelConfig(**blob["model_config"])
        markers = [
            StoredMarker(
                str(r["name"]),
                np.asarray(r["leds"], dtype=np.float64).reshape(-1, 3),
                None if r["normal"] is None else np.asarray(r["normal"], dtype=np.float64),
            )
            for r in blob["markers"]
        ]
        if len(markers) != config.n_markers or config.n_slots != sum(len(m.leds) for m in markers):
            raise ValueError("markers do not match the model's classes")
        model = RecognizerNet(config)
        model.load_state_dict(blob["state_dict"], strict=True)
    except (TypeError, ValueError, KeyError, RuntimeError) as exc:
        raise ModelFileError(
            f"inconsistent weights file: {str(exc).splitlines()[0][:120]}", path=path
        ) from None
    model.eval()
    return LoadedWeights(model, markers, dict(blob["metadata"]), path)
