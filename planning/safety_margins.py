"""The clearances a plan must keep [m]: to the nerve canal, to roots, between implants
(defaults 2 / 1.5 / 3 mm, the usual surgical rules of thumb)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from planning import _fields as F

MM = F.MM
KINDS = ("nerve", "root", "implant")


@dataclass(frozen=True)
class Margins:
    """Required clearances [m]: to the nerve canal, to roots, between implants."""

    nerve: float = 2.0 * MM
    root: float = 1.5 * MM
    implant: float = 3.0 * MM

    def __post_init__(self) -> None:
        for name in KINDS:
            F.size_m(getattr(self, name), f"margins.{name}", 0.0, 10 * MM, "a margin")

    def for_kind(self, kind: str) -> float:
        return float(getattr(self, kind))

    def to_dict(self) -> dict[str, float]:
        return {k: F.mm(getattr(self, k)) for k in KINDS}

    @staticmethod
    def from_dict(d: Any, path: str = "safety.margins_mm") -> Margins:
        d = F.mapping(d, path)
        F.check_keys(d, path, (), KINDS)
        vals = {k: F.size_mm(d[k], F.join(path, k), 0.0, 10 * MM) for k in KINDS if k in d}
        return Margins(**vals)
