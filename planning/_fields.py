"""Reading JSON documents field by field, with errors that name the field.

Private helpers shared by the plan, safety and case modules.  Every reader takes
the dotted ``path`` of the field (``implants[0].diameter_mm``) so the error names
exactly what is wrong.  Values in files are millimetres; the readers return metres.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from planning.errors import FileFormatError, InputError, UnitsError
from planning.se3 import Array

MM = 1e-3  #: one millimetre [m]


def join(path: str, key: str | int) -> str:
    """``join("implants", 0) == "implants[0]"``, ``join("a", "b") == "a.b"``."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def mapping(value: Any, path: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise FileFormatError(
            field=path or "document", value=type(value).__name__, expected="a JSON object"
        )
    return value


def check_keys(
    d: Mapping[str, Any], path: str, required: Iterable[str], optional: Iterable[str] = ()
) -> None:
    """Refuse missing required keys and unknown keys (typos such as ``diamter_mm``)."""
    required = tuple(required)
    allowed = set(required) | set(optional)
    for key in required:
        if key not in d:
            raise FileFormatError(
                field=join(path, key), value="missing", expected="a required field"
            )
    for key in d:
        if key not in allowed:
            raise FileFormatError(
                field=join(path, key),
                value="unknown field",
                expected="one of " + ", ".join(sorted(allowed)),
            )


def number(value: Any, path: str, unit: str = "") -> float:
    """A finite JSON number (bools refused)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(
            field=path,
            value=repr(value) if isinstance(value, str) else value,
            expected=f"a finite number{' in ' + unit if unit else ''}",
        )
    return float(value)


def text(value: Any, path: str, max_len: int = 256, allow_empty: bool = True) -> str:
    if not isinstance(value, str):
        raise InputError(field=path, value=type(value).__name__, expected="a string")
    if len(value) > max_len:
        raise InputError(
            field=path, value=f"{len(value)} characters", expected=f"at most {max_len} characters"
        )
    if not allow_empty and not value.strip():
        raise InputError(field=path, value="empty", expected="a non-empty string")
    return value


def size_m(value_m: float, path: str, lo_m: float, hi_m: float, what: str = "") -> float:
    """Check a size given in metres (code side); a value that fits the range once divided
    by 1000 is reported as a units mix-up (mm given where m is expected)."""
    v = number(value_m, path, "m")
    rng = f"{lo_m / MM:g}–{hi_m / MM:g} mm ({lo_m:g}–{hi_m:g} m)"
    if lo_m <= v <= hi_m:
        return v
    if lo_m <= v * MM <= hi_m:
        raise UnitsError(
            field=path,
            value=f"{v:g} m",
            expected=f"{what or 'a size'} in metres, {rng}; the value looks like millimetres",
        )
    raise InputError(field=path, value=f"{v:g} m", expected=rng)


def size_mm(value: Any, path: str, lo_m: float, hi_m: float) -> float:
    """Read a size stored in millimetres, check its range and return metres.  A value
    that fits the range once multiplied by 1000 is reported as metres in a mm file."""
    v = number(value, path, "mm")
    lo, hi = lo_m / MM, hi_m / MM
    if lo <= v <= hi:
        return v * MM
    if lo <= v / MM <= hi:
        raise UnitsError(
            field=path,
            value=v,
            expected=f"{lo:g}–{hi:g} mm; the value looks like metres in a millimetre file",
        )
    raise InputError(field=path, value=v, expected=f"{lo:g}–{hi:g} mm")


def vector(value: Any, path: str, n: int = 3, unit: str = "mm") -> Array:
    """A list of ``n`` finite numbers (returned as given, no unit conversion)."""
    if (
        not isinstance(value, (list, tuple))
        or len(value) != n
        or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)
    ):
        raise InputError(field=path, value=value, expected=f"a list of {n} numbers in {unit}")
    arr = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise InputError(field=path, value=value, expected=f"{n} finite numbers in {unit}")
    return arr


def point_mm(value: Any, path: str) -> Array:
    """A 3-D point stored in mm, returned in metres."""
    return vector(value, path) * MM


def points_mm(value: Any, path: str, min_count: int = 1) -> Array:
    """A list of 3-D points stored in mm, returned as an (N, 3) array in metres."""
    if not isinstance(value, (list, tuple)) or len(value) < min_count:
        raise InputError(
            field=path,
            value=value if not isinstance(value, list) else f"{len(value)} points",
            expected=f"a list of at least {min_count} points",
        )
    return np.stack([point_mm(p, join(path, i)) for i, p in enumerate(value)])


def mm_list(p_m: Array) -> list[float]:
    """Metres → a JSON list in mm, rounded to 1 nm so files stay readable."""
    return [round(float(v) / MM, 6) for v in np.asarray(p_m, dtype=np.float64).ravel()]


def mm(v_m: float) -> float:
    return round(float(v_m) / MM, 6)
