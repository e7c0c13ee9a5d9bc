"""A planned implant in CT coordinates and its path frame.

An :class:`Implant` is the planned implant body from its entry (platform) point to its
apex, with diameter, length, drilling depth and FDI site.  Its path frame
``T_ct_path`` (DESIGN.md, paper eq. 1 ``F_path``) has its origin at the entry and z
toward the apex; the roll is fixed deterministically: x_path is the CT x axis
projected perpendicular to the implant axis (CT y when the axis is along x).

In a plan file (see :mod:`planning.plan`) an implant is, in millimetres::

    {"site": 36, "entry_mm": [x, y, z], "apex_mm": [x, y, z],
     "diameter_mm": 4.1, "length_mm": 10, "drill_depth_mm": 10.5, "label": ""}

or gives ``"axis"`` (a direction) and ``"length_mm"`` instead of ``"apex_mm"``.
Errors name the exact field and value that is wrong.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from planning import _fields as F
from planning.errors import FileFormatError, InputError, PlanError, UnitsError
from planning.fdi import ToothSite, parse_fdi
from planning.se3 import Array, as_array, frame_from_z

MM = F.MM
DIAMETER_RANGE = (2.5 * MM, 7.0 * MM)  #: implant diameter [m]
LENGTH_RANGE = (4.0 * MM, 20.0 * MM)  #: implant length [m]
DRILL_EXTRA = 3.0 * MM  #: drilling depth may exceed the implant length by this much [m]
MAX_COORD = 2.0  #: |CT coordinate| beyond this [m] means millimetres were given
PATH_HINT = (1.0, 0.0, 0.0)  #: roll reference of T_ct_path: the CT x axis


@contextmanager
def _plan_errors() -> Iterator[None]:
    """Re-raise generic value errors as :class:`PlanError` (subclasses pass unchanged)."""
    try:
        yield
    except InputError as exc:
        if type(exc) is not InputError:
            raise
        raise PlanError(
            exc.detail, field=exc.field, value=exc.value, expected=exc.expected
        ) from None


def _coords(p: ArrayLike, name: str) -> Array:
    arr = as_array(p, (3,), name)
    if np.max(np.abs(arr)) > MAX_COORD:
        raise UnitsError(
            field=name,
            value=arr,
            expected="CT coordinates in metres (|x| ≤ 2 m); the value looks like millimetres",
        )
    return arr


@dataclass(frozen=True)
class Implant:
    """One planned implant, in CT coordinates.

    Attributes
    ----------
    site: FDI tooth code (e.g. 36).
    entry: platform (entry) point [m].
    apex: apex point [m]; the implant length is ``|apex − entry|``.
    diameter: implant diameter [m] (2.5–7 mm).
    drill_depth: planned drilling depth along the axis from the entry [m]; defaults
        to the length; at most length + 3 mm.
    length: optional, checked against ``|apex − entry|`` (±0.05 mm) when given.
    label: free text (implant system, reference).
    """

    site: int
    entry: Array
    apex: Array
    diameter: float
    drill_depth: float | None = None
    length: float | None = None
    label: str = ""

    def __post_init__(self) -> None:
        with _plan_errors():
            code = parse_fdi(self.site, "implant.site").code
            name = f"implant {code}"
            entry = _coords(self.entry, f"{name}.entry")
            apex = _coords(self.apex, f"{name}.apex")
            dist = float(np.linalg.norm(apex - entry))
            if dist < 1e-6:
                raise PlanError(
                    field=f"{name}.apex", value=apex, expected="a point distinct from the entry"
                )
            F.size_m(dist, f"{name} length |apex − entry|", *LENGTH_RANGE, "an implant length")
            if self.length is not None and abs(float(self.length) - dist) > 0.05 * MM:
                raise PlanError(
                    field=f"{name}.length",
                    value=f"{float(self.length) / MM:g} mm",
                    expected=f"|apex − entry| = {dist / MM:.3f} mm (±0.05 mm)",
                )
            F.size_m(self.diameter, f"{name}.diameter", *DIAMETER_RANGE, "an implant diameter")
            depth = dist if self.drill_depth is None else float(self.drill_depth)
            F.size_m(depth, f"{name}.drill_depth", 1.0 * MM, dist + DRILL_EXTRA, "a drilling depth")
            F.text(self.label, f"{name}.label", 256)
        object.__setattr__(self, "site", code)
        object.__setattr__(self, "entry", entry)
        object.__setattr__(self, "apex", apex)
        object.__setattr__(self, "length", dist)
        object.__setattr__(self, "diameter", float(self.diameter))
        object.__setattr__(self, "drill_depth", depth)

    @staticmethod
    def from_axis(
        site: int,
        entry: ArrayLike,
        axis: ArrayLike,
        length: float,
        diameter: float,
        drill_depth: float | None = None,
        label: str = "",
    ) -> Implant:
        """An implant from its entry [m], a direction ``axis`` (any norm) and ``length`` [m]."""
        with _plan_errors():
            a = as_array(axis, (3,), "implant.axis")
            n = float(np.linalg.norm(a))
            if n < 1e-12:
                raise PlanError(field="implant.axis", value=a, expected="a non-zero direction")
            length = F.size_m(length, "implant.length", *LENGTH_RANGE, "an implant length")
        entry = _coords(entry, "implant.entry")
        return Implant(site, entry, entry + a / n * length, diameter, drill_depth, None, label)

    @property
    def fdi(self) -> ToothSite:
        return parse_fdi(self.site)

    @property
    def axis(self) -> Array:
        """Unit vector from entry toward apex (ct)."""
        d = self.apex - self.entry
        return d / np.linalg.norm(d)

    @property
    def radius(self) -> float:
        return self.diameter / 2.0

    @property
    def drill_end(self) -> Array:
        """The planned bottom of the osteotomy [m], ct."""
        return self.point_at(float(self.drill_depth))

    def point_at(self, depth: float) -> Array:
        """The point at ``depth`` [m] along the axis from the entry (ct)."""
        return self.entry + float(depth) * self.axis

    @property
    def T_ct_path(self) -> Array:
        """Pose of the planned path in ct: origin at the entry, z toward the apex, x the
        CT x axis projected perpendicular to z (deterministic roll)."""
        return frame_from_z(self.axis, self.entry, PATH_HINT)

    def to_dict(self) -> dict[str, Any]:
        return {
            "site": self.site,
            "entry_mm": F.mm_list(self.entry),
            "apex_mm": F.mm_list(self.apex),
            "diameter_mm": F.mm(self.diameter),
            "length_mm": F.mm(self.length),
            "drill_depth_mm": F.mm(self.drill_depth),
            "label": self.label,
        }

    @staticmethod
    def from_dict(d: Any, path: str = "implant") -> Implant:
        """Parse one implant entry of a plan file (mm), naming ``path`` in errors."""
        d = F.mapping(d, path)
        F.check_keys(
            d,
            path,
            ("site", "entry_mm", "diameter_mm"),
            ("apex_mm", "axis", "length_mm", "drill_depth_mm", "label"),
        )
        with _plan_errors():
            site = parse_fdi(d["site"], F.join(path, "site")).code
            entry = F.point_mm(d["entry_mm"], F.join(path, "entry_mm"))
            if ("apex_mm" in d) == ("axis" in d):
                raise FileFormatError(
                    field=f"{path}.apex_mm/axis",
                    value="both" if "axis" in d else "neither",
                    expected="exactly one of apex_mm or axis",
                )
            length = None
            if "length_mm" in d:
                length = F.size_mm(d["length_mm"], F.join(path, "length_mm"), *LENGTH_RANGE)
            if "apex_mm" in d:
                apex = F.point_mm(d["apex_mm"], F.join(path, "apex_mm"))
                dist = float(np.linalg.norm(apex - entry))
                if dist < 1e-9:
                    raise PlanError(
                        field=F.join(path, "apex_mm"),
                        value=d["apex_mm"],
                        expected="a point distinct from entry_mm",
                    )
                F.size_mm(dist / MM, f"{path} |apex_mm − entry_mm|", *LENGTH_RANGE)
            else:
                axis = F.vector(d["axis"], F.join(path, "axis"), unit="any unit (a direction)")
                if np.linalg.norm(axis) < 1e-12:
                    raise PlanError(
                        field=F.join(path, "axis"), value=d["axis"], expected="a non-zero direction"
                    )
                if length is None:
                    raise FileFormatError(
                        field=F.join(path, "length_mm"),
                        value="missing",
                        expected="a length when the axis is given",
                    )
                apex = entry + axis / np.linalg.norm(axis) * length
            diameter = F.size_mm(d["diameter_mm"], F.join(path, "diameter_mm"), *DIAMETER_RANGE)
            depth = None
            if "drill_depth_mm" in d:
                max_mm = float(np.linalg.norm(apex - entry) + DRILL_EXTRA) / MM
                depth = F.size_mm(
                    d["drill_depth_mm"], F.join(path, "drill_depth_mm"), 1.0 * MM, max_mm * MM
                )
            label = F.text(d.get("label", ""), F.join(path, "label"), 256)
            if length is not None and "apex_mm" in d and abs(length - dist) > 0.05 * MM:
                raise PlanError(
                    field=F.join(path, "length_mm"),
                    value=d["length_mm"],
                    expected=f"|apex_mm − entry_mm| = {dist / MM:.3f} mm (±0.05)",
                )
        return Implant(site, entry, apex, diameter, depth, None, label)
