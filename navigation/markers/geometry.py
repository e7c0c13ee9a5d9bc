"""LED marker geometry: the paper's T, L and Seven patterns and custom markers (paper III.A).

A marker is a rigid set of 3–8 IR LEDs given in its own frame ``marker`` [m].  Active LEDs
shine forward only, along the marker ``normal`` (``None`` = omnidirectional LEDs, e.g.
retro-reflective spheres); the identification uses that facing to tell a planar pattern
from its 180° flip.

The three default patterns (paper Fig. 5: "each pattern differs in positions of 5 IR-LEDs,
while a distance between IR-LEDs is a constant ... 20 millimeters") are planar, on a 20 mm
grid, neighbouring LEDs 20 mm apart, normal ``+z``.  Seen from the front (from ``+z``, x to
the right, y up) they read as the letters.  Coordinates in mm (z = 0 for all):

=======  =================================================  ==========================
marker   LEDs ``(x, y)`` [mm]                              shape (free pentomino)
=======  =================================================  ==========================
T        (-20, 0) (0, 0) (20, 0) (0, -20) (0, -40)          bar of 3, stem of 2 — "T"
L        (0, 60) (0, 40) (0, 20) (0, 0) (20, 0)             column of 4, foot of 1 — "L"
Seven    (-40, 0) (-20, 0) (0, 0) (0, -20) (0, -40)         bar of 3, stem of 2 down
                                                            from the right end — "V"
=======  =================================================  ==========================

The origin is the LED where the strokes meet.  With five LEDs edge-connected on a grid
there are only twelve shapes (the pentominoes) and only T, L and V look like the letters
T, L and 7, so these three are *the* distinguishable choice (L's "column of 4" and the
Seven's "bar of 3 + 2" are the only ways to make an L and a 7 that differ from each other).
They are told apart when all five LEDs are seen, but with hidden LEDs some views are
congruent across markers — see :mod:`navigation.markers.design` and the README.

File format (JSON, millimetres; ``normal`` optional)::

    {"name": "probe", "leds_mm": [[x, y, z], ...], "normal": [0, 0, 1]}
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from planning.atomic import atomic_write_json
from planning.errors import (
    FileAccessError,
    FileFormatError,
    GeometryError,
    InputError,
    ShapeError,
    UnitsError,
)
from planning.se3 import Array

#: Allowed number of LEDs on one marker.
MIN_LEDS, MAX_LEDS = 3, 8
#: Two LEDs closer than this [m] are the same LED entered twice.
MIN_LED_SPACING = 2.0e-3
#: A marker whose LEDs are all within this distance [m] of one line is collinear.
MIN_LINE_OFFSET = 2.0e-3
#: Plausible marker size (largest LED-to-LED distance) [m]; outside → wrong units.
MIN_EXTENT, MAX_EXTENT = 1.0e-3, 0.5

#: Grid pitch of the default patterns [m] (paper III.A).
GRID = 0.020


def _readonly(a: Array) -> Array:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class MarkerGeometry:
    """A rigid LED marker.

    Attributes
    ----------
    name: unique name (``"T"``, ``"L"``, ``"Seven"`` or a custom one).
    leds: (N, 3) LED positions in the marker frame [m], 3 ≤ N ≤ 8.
    normal: (3,) unit emission direction in the marker frame, or ``None`` for
        omnidirectional LEDs.

    Validated on construction: 3–8 LEDs, finite, no two LEDs closer than 2 mm, not all
    on one line, largest extent 1–500 mm (else :class:`UnitsError`: the numbers were
    probably given in the wrong unit).  Field names in errors read ``<name>.leds_mm[i]``
    since that is what a user edits.
    """

    name: str
    leds: Array
    normal: Array | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise InputError(field="marker.name", value=self.name, expected="a non-empty string")
        leds = _validate_leds(self.name, self.leds, scale=1000.0)
        object.__setattr__(self, "leds", _readonly(leds))
        if self.normal is not None:
            object.__setattr__(self, "normal", _readonly(_validate_normal(self.name, self.normal)))

    # --- derived quantities ------------------------------------------------------------

    @property
    def n_leds(self) -> int:
        return int(self.leds.shape[0])

    @property
    def distances(self) -> Array:
        """(N, N) LED-to-LED distances [m]."""
        d = self.leds[:, None, :] - self.leds[None, :, :]
        return np.sqrt(np.einsum("ijk,ijk->ij", d, d))

    @property
    def extent(self) -> float:
        """Largest LED-to-LED distance [m]."""
        return float(self.distances.max())

    @property
    def is_planar(self) -> bool:
        """True when every LED is within 0.1 mm of the best-fit plane."""
        q = self.leds - self.leds.mean(axis=0)
        return bool(np.linalg.svd(q, compute_uv=False)[2] / np.sqrt(self.n_leds) < 1e-4)

    def segments(self) -> Array:
        """Sorted lengths [m] of the N(N−1)/2 LED-to-LED segments."""
        iu = np.triu_indices(self.n_leds, 1)
        return np.sort(self.distances[iu])

    def to_json_dict(self) -> dict[str, Any]:
        """The file form (millimetres)."""
        out: dict[str, Any] = {
            "name": self.name,
            "leds_mm": np.round(self.leds * 1000.0, 6).tolist(),
        }
        if self.normal is not None:
            out["normal"] = np.round(self.normal, 12).tolist()
        return out

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MarkerGeometry):
            return NotImplemented
        if self.name != other.name or self.leds.shape != other.leds.shape:
            return False
        if (self.normal is None) != (other.normal is None):
            return False
        same_normal = self.normal is None or np.allclose(self.normal, other.normal, atol=1e-9)
        return bool(np.allclose(self.leds, other.leds, atol=1e-9) and same_normal)

    def __hash__(self) -> int:
        return hash((self.name, self.n_leds))

    def __repr__(self) -> str:
        normal = "omni" if self.normal is None else np.round(self.normal, 3).tolist()
        return f"MarkerGeometry({self.name!r}, {self.n_leds} LEDs, normal={normal})"


def _validate_leds(name: str, leds: ArrayLike, scale: float, where: str = "") -> Array:
    """Check an LED array and return it in metres.

    ``scale`` is the number of mm per input unit: 1000 for the class (metres), 1 for
    files (mm).  Messages speak mm, the unit of the files.
    """
    field = f"{name}.leds_mm"
    detail = where or None
    rows = leds if isinstance(leds, (list, tuple)) else None
    if rows is not None:
        for i, p in enumerate(rows):
            if np.ndim(p) != 1 or len(p) != 3:
                raise ShapeError(detail, field=f"{field}[{i}]", value=p, expected="[x, y, z]")
    try:
        arr = np.asarray(leds, dtype=np.float64) * scale  # mm
    except (TypeError, ValueError):
        raise ShapeError(
            detail, field=field, value=leds, expected="a list of [x, y, z] numbers"
        ) from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ShapeError(detail, field=field, value=f"shape {arr.shape}", expected="N×3 rows")
    n = arr.shape[0]
    if not MIN_LEDS <= n <= MAX_LEDS:
        raise GeometryError(
            detail, field=field, value=f"{n} LEDs", expected=f"{MIN_LEDS} to {MAX_LEDS} LEDs"
        )
    finite = np.all(np.isfinite(arr), axis=1)
    if not finite.all():
        i = int(np.argmin(finite))
        raise ShapeError(detail, field=f"{field}[{i}]", value=arr[i], expected="finite numbers")
    d = np.linalg.norm(arr[:, None, :] - arr[None, :, :], axis=2)
    extent = float(d.max())
    lo, hi = MIN_EXTENT * 1e3, MAX_EXTENT * 1e3
    if not lo <= extent <= hi:
        if scale == 1.0:
            hint = "the values look like metres; marker files are in mm" if extent < lo else ""
        else:
            hint = "the values look like mm; MarkerGeometry takes metres" if extent > hi else ""
        hint = "; ".join(h for h in (hint, where) if h)
        raise UnitsError(
            hint or None,
            field=field,
            value=f"largest LED spacing {extent:.4g} mm",
            expected=f"a marker {lo:g} to {hi:g} mm across",
        )
    iu, ju = np.triu_indices(n, 1)
    close = d[iu, ju] < MIN_LED_SPACING * 1e3
    if close.any():
        k = int(np.argmax(close))
        i, j = int(iu[k]), int(ju[k])
        raise GeometryError(
            detail,
            field=f"{field}[{j}]",
            value=f"{d[i, j]:.3g} mm from {field}[{i}]",
            expected=f"LEDs at least {MIN_LED_SPACING * 1e3:g} mm apart (duplicate LED?)",
        )
    q = arr - arr.mean(axis=0)
    _, _, vt = np.linalg.svd(q)
    off_line = float(np.linalg.norm(q - np.outer(q @ vt[0], vt[0]), axis=1).max())
    if off_line < MIN_LINE_OFFSET * 1e3:
        raise GeometryError(
            detail,
            field=field,
            value=f"all LEDs within {off_line:.3g} mm of one line",
            expected=f"non-collinear LEDs (one at least {MIN_LINE_OFFSET * 1e3:g} mm off the line)",
        )
    return arr / 1000.0


def _validate_normal(name: str, normal: ArrayLike, where: str = "") -> Array:
    field = f"{name}.normal"
    try:
        n = np.asarray(normal, dtype=np.float64)
    except (TypeError, ValueError):
        raise ShapeError(
            where or None, field=field, value=normal, expected="[nx, ny, nz] or null"
        ) from None
    if n.shape != (3,) or not np.all(np.isfinite(n)):
        raise ShapeError(
            where or None, field=field, value=normal, expected="3 finite numbers [nx, ny, nz]"
        )
    norm = float(np.linalg.norm(n))
    if norm < 1e-9:
        raise GeometryError(
            where or None, field=field, value=normal, expected="a non-zero direction"
        )
    return n / norm


# --- the defaults --------------------------------------------------------------------------

_DEFAULTS_GRID: dict[str, list[tuple[int, int]]] = {
    "T": [(-1, 0), (0, 0), (1, 0), (0, -1), (0, -2)],
    "L": [(0, 3), (0, 2), (0, 1), (0, 0), (1, 0)],
    "Seven": [(-2, 0), (-1, 0), (0, 0), (0, -1), (0, -2)],
}


def default_markers() -> list[MarkerGeometry]:
    """The paper's T, L and Seven markers (5 LEDs, 20 mm grid, planar, normal +z).

    See the module docstring for the coordinates and why these layouts.
    """
    out = []
    for name, cells in _DEFAULTS_GRID.items():
        leds = np.array([(x * GRID, y * GRID, 0.0) for x, y in cells])
        out.append(MarkerGeometry(name, leds, np.array([0.0, 0.0, 1.0])))
    return out


def default_marker(name: str) -> MarkerGeometry:
    """One default marker by name (``"T"``, ``"L"`` or ``"Seven"``)."""
    for m in default_markers():
        if m.name == name:
            return m
    raise InputError(field="marker", value=name, expected=f"one of {list(_DEFAULTS_GRID)}")


# --- files ---------------------------------------------------------------------------------


def marker_from_dict(data: Any, where: str = "") -> MarkerGeometry:
    """Build a marker from the JSON form (``leds_mm`` in millimetres)."""
    if not isinstance(data, dict):
        raise FileFormatError(
            where or None, field="marker", value=type(data).__name__, expected="a JSON object"
        )
    name = data.get("name")
    if not isinstance(name, str) or not name.strip():
        raise FileFormatError(
            where or None, field="name", value=name, expected="a non-empty string"
        )
    if "leds_mm" not in data:
        raise FileFormatError(
            where or None,
            field=f"{name}.leds_mm",
            value="missing",
            expected="a list of [x, y, z] LED positions in mm",
        )
    raw = data["leds_mm"]
    if not isinstance(raw, list):
        raise ShapeError(
            where or None, field=f"{name}.leds_mm", value=raw, expected="a list of [x, y, z]"
        )
    for i, p in enumerate(raw):
        if (
            not isinstance(p, list)
            or len(p) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in p)
        ):
            raise ShapeError(
                where or None,
                field=f"{name}.leds_mm[{i}]",
                value=p,
                expected="[x, y, z] as three numbers in mm",
            )
    leds = _validate_leds(name, raw, scale=1.0, where=where)
    normal = data.get("normal")
    if normal is not None:
        normal = _validate_normal(name, normal, where)
    return MarkerGeometry(name, leds, normal)


def load_marker(path: str | os.PathLike[str]) -> MarkerGeometry:
    """Load a marker JSON file (see the module docstring for the format).

    Raises
    ------
    FileAccessError: the file cannot be read (missing, a directory, no permission).
    FileFormatError: not UTF-8 text, not JSON, or a required field is missing.
    ShapeError / GeometryError / UnitsError: bad LED list (field ``<name>.leds_mm[i]``).
    """
    p = Path(path)
    if p.is_dir():
        raise FileAccessError(field="marker file", value=str(p), expected="a file, not a directory")
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise FileAccessError(
            f"cannot read marker file: {exc.strerror}", field="path", value=str(p)
        ) from None
    except UnicodeDecodeError as exc:
        raise FileFormatError(
            f"not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start}); "
            "a marker file is JSON",
            path=str(p),
        ) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FileFormatError(
            f"not valid JSON (line {exc.lineno}: {exc.msg})", path=str(p)
        ) from None
    return marker_from_dict(data, where=f"in {p}")


def save_marker(marker: MarkerGeometry, path: str | os.PathLike[str]) -> Path:
    """Write ``marker`` as JSON (millimetres), atomically."""
    return atomic_write_json(path, marker.to_json_dict())


__all__ = [
    "GRID",
    "MAX_LEDS",
    "MIN_LEDS",
    "MarkerGeometry",
    "default_marker",
    "default_markers",
    "load_marker",
    "marker_from_dict",
    "save_marker",
]
