"""The result of the clearance check: one :class:`Clearance` per implant and structure, and
the plan's :class:`SafetyReport` (verdict safe / incomplete / unsafe, and why)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from planning import _fields as F
from planning.safety_margins import Margins
from planning.se3 import Array

MM = F.MM


class Clearance(NamedTuple):
    """One clearance of one planned implant to one structure.

    ``distance`` is surface to surface [m] (negative = overlap), ``margin`` the required
    value [m]; ``point_implant``/``point_structure`` the closest points on the two axes
    (ct, [m]); ``depth`` [m] the position of ``point_implant`` along the implant axis."""

    implant: str
    structure: str
    kind: str
    distance: float
    margin: float
    point_implant: Array
    point_structure: Array
    depth: float

    @property
    def ok(self) -> bool:
        return self.distance >= self.margin

    def to_dict(self) -> dict[str, Any]:
        return {
            "implant": self.implant,
            "structure": self.structure,
            "kind": self.kind,
            "distance_mm": F.mm(self.distance),
            "margin_mm": F.mm(self.margin),
            "ok": self.ok,
            "depth_mm": F.mm(self.depth),
            "closest_implant_mm": F.mm_list(self.point_implant),
            "closest_structure_mm": F.mm_list(self.point_structure),
        }

    def describe(self) -> str:
        verdict = "ok" if self.ok else "TOO CLOSE"
        return (
            f"implant {self.implant} ↔ {self.kind} '{self.structure}': "
            f"{self.distance / MM:.2f} mm (margin {self.margin / MM:.2f} mm) {verdict}"
        )


@dataclass(frozen=True)
class SafetyReport:
    """Every clearance of a plan, its verdict, and what could not be checked.

    ``unchecked`` lists what the plan gives no structure for (no nerve canal at a
    mandibular posterior site, no safety structures at all): the plan is then not
    *safe* but *incomplete*.  ``placement`` lists implants that cannot be where the plan
    puts them (outside the CT volume, or far from every fiducial): the plan is *unsafe*.
    ``warnings`` are notes that change no verdict.
    """

    clearances: tuple[Clearance, ...]
    margins: Margins
    warnings: tuple[str, ...] = ()
    overridden: bool = False
    unchecked: tuple[str, ...] = ()
    placement: tuple[str, ...] = ()

    @property
    def violations(self) -> tuple[Clearance, ...]:
        return tuple(c for c in self.clearances if not c.ok)

    @property
    def complete(self) -> bool:
        """True when every structure a clearance is needed to was in the plan."""
        return not self.unchecked

    @property
    def verdict(self) -> str:
        """``"unsafe"`` (a clearance below its margin or an implant out of place),
        ``"incomplete"`` (nothing below margin, but something not checked) or ``"safe"``."""
        if self.violations or self.placement:
            return "unsafe"
        return "incomplete" if self.unchecked else "safe"

    @property
    def safe(self) -> bool:
        """True only when every clearance was checked and meets its margin."""
        return self.verdict == "safe"

    def describe(self) -> str:
        """One line: the verdict and why."""
        if self.verdict == "safe":
            return "plan is safe"
        if self.verdict == "incomplete":
            return "plan safety INCOMPLETE (not checked): " + "; ".join(self.unchecked)
        parts = [f"{len(self.violations)} clearance(s) below margin"] if self.violations else []
        return "plan is UNSAFE: " + "; ".join(parts + list(self.placement))

    def min_clearance(self, kind: str | None = None) -> float:
        """Smallest clearance [m] (of one ``kind``), +inf when there is none."""
        vals = [c.distance for c in self.clearances if kind is None or c.kind == kind]
        return min(vals) if vals else float("inf")

    def to_dict(self) -> dict[str, Any]:
        m = self.min_clearance()
        return {
            "safe": self.safe,
            "verdict": self.verdict,
            "complete": self.complete,
            "overridden": self.overridden,
            "margins_mm": self.margins.to_dict(),
            "min_clearance_mm": F.mm(m) if np.isfinite(m) else None,
            "violations": len(self.violations),
            "clearances": [c.to_dict() for c in self.clearances],
            "unchecked": list(self.unchecked),
            "placement": list(self.placement),
            "warnings": list(self.warnings),
        }
