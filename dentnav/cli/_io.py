"""Helpers shared by the CLI commands: JSON output and argument parsing in mm."""

from __future__ import annotations

import json
import sys
from typing import Any

import numpy as np

from planning.errors import InputError


def jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays (recursively) into plain JSON types."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def emit_json(obj: Any) -> None:
    """Print ``obj`` as one JSON document on stdout."""
    json.dump(jsonable(obj), sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def parse_vector_mm(text: str, field: str, n: int = 3) -> np.ndarray:
    """Parse ``"x,y,z"`` (millimetres) into a vector in metres."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise InputError(
            field=field, value=text, expected=f"{n} comma-separated numbers in mm"
        ) from None
    if len(values) != n or not np.all(np.isfinite(values)):
        raise InputError(
            field=field, value=text, expected=f"{n} comma-separated finite numbers in mm"
        )
    return np.asarray(values) / 1000.0
