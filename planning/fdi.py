"""FDI (ISO 3950) two-digit tooth notation for the permanent dentition.

The first digit is the quadrant seen from the patient: 1 upper right, 2 upper left,
3 lower left, 4 lower right; the second digit is the position from the midline,
1 (central incisor) to 8 (third molar).  So 36 is the lower-left first molar, a
frequent implant site.  Deciduous teeth (51–85) are not implant sites and are
refused, as is anything else.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from planning.errors import PlanError

#: Position (second digit) → tooth name.
TOOTH_NAMES = {
    1: "central incisor",
    2: "lateral incisor",
    3: "canine",
    4: "first premolar",
    5: "second premolar",
    6: "first molar",
    7: "second molar",
    8: "third molar",
}

QUADRANTS = {
    1: ("maxilla", "right"),
    2: ("maxilla", "left"),
    3: ("mandible", "left"),
    4: ("mandible", "right"),
}

EXPECTED = "a permanent-tooth FDI code 11–18, 21–28, 31–38 or 41–48"


@dataclass(frozen=True)
class ToothSite:
    """One permanent tooth position.

    Attributes: ``code`` (e.g. 36), ``quadrant`` (1–4), ``position`` (1–8 from the
    midline), ``jaw`` (``"maxilla"``/``"mandible"``), ``side`` (the patient's
    ``"right"``/``"left"``) and ``name`` (``"first molar"``).
    """

    code: int
    quadrant: int
    position: int
    jaw: str
    side: str
    name: str

    @property
    def is_posterior(self) -> bool:
        """Premolars and molars (positions 4–8)."""
        return self.position >= 4

    @property
    def is_mandibular(self) -> bool:
        return self.jaw == "mandible"

    @property
    def label(self) -> str:
        """Human label, e.g. ``"36 (lower left first molar)"``."""
        upper = "upper" if self.jaw == "maxilla" else "lower"
        return f"{self.code} ({upper} {self.side} {self.name})"

    def __str__(self) -> str:
        return str(self.code)


def parse_fdi(value: Any, field: str = "site") -> ToothSite:
    """Parse an FDI code given as an int (``36``) or a string (``"36"``).

    Raises :class:`PlanError` naming ``field`` for anything that is not a permanent
    tooth (``19``, ``51``, ``9``, ``"3-6"``, ``True``...).
    """
    code: int | None = None
    if isinstance(value, bool):
        code = None
    elif isinstance(value, int):
        code = value
    elif isinstance(value, float) and value.is_integer():
        code = int(value)
    elif isinstance(value, str) and value.strip().isdigit() and len(value.strip()) == 2:
        code = int(value.strip())
    if code is None or not (10 <= code <= 99):
        raise PlanError(field=field, value=value, expected=EXPECTED)
    quadrant, position = divmod(code, 10)
    if quadrant not in QUADRANTS or position not in TOOTH_NAMES:
        raise PlanError(field=field, value=value, expected=EXPECTED)
    jaw, side = QUADRANTS[quadrant]
    return ToothSite(code, quadrant, position, jaw, side, TOOTH_NAMES[position])


def is_valid(value: Any) -> bool:
    """True when ``value`` is a permanent-tooth FDI code."""
    try:
        parse_fdi(value)
    except PlanError:
        return False
    return True


def quadrant(value: Any) -> int:
    """Quadrant 1–4 of an FDI code."""
    return parse_fdi(value).quadrant


def jaw(value: Any) -> str:
    """``"maxilla"`` or ``"mandible"``."""
    return parse_fdi(value).jaw


def neighbours(value: Any) -> tuple[int, ...]:
    """The teeth adjacent along the arch: same quadrant ±1, and across the midline
    for the central incisors (11↔21, 31↔41)."""
    site = parse_fdi(value)
    out: list[int] = []
    if site.position == 1:
        other = {1: 2, 2: 1, 3: 4, 4: 3}[site.quadrant]
        out.append(other * 10 + 1)
    else:
        out.append(site.code - 1)
    if site.position < 8:
        out.append(site.code + 1)
    return tuple(sorted(out))


def all_sites() -> tuple[int, ...]:
    """The 32 permanent FDI codes in quadrant order."""
    return tuple(q * 10 + p for q in QUADRANTS for p in TOOTH_NAMES)
