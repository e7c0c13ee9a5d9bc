"""The implant plan: planned implants, stent fiducials and safety structures in CT coordinates.

An :class:`Implant` is the planned implant body from its entry (platform) point to its
apex, with diameter, length, drilling depth and FDI site.  Its path frame
``T_ct_path`` (DESIGN.md, paper eq. 1 ``F_path``) has its origin at the entry and z
toward the apex; the roll is fixed deterministically: x_path is the CT x axis
projected perpendicular to the implant axis (CT y when the axis is along x).

An :class:`ImplantPlan` holds one or more implants, the stent fiducials
``PLM1..PLMn`` (the points digitized in procedure steps 8–10, paper IV), the
:class:`~planning.safety.SafetyStructures` and a reference to the CT series.

On disk: JSON, millimetres, ``"schema_version": 1``::

    {"schema_version": 1, "kind": "dentnav.implant_plan", "units": "mm",
     "ct": {"series_uid": "1.2.…", "path": "ct"},
     "implants": [{"site": 36, "entry_mm": [x, y, z], "apex_mm": [x, y, z],
                   "diameter_mm": 4.1, "length_mm": 10, "drill_depth_mm": 10.5}],
     "fiducials_mm": {"PLM1": [x, y, z], "PLM2": [...], "PLM3": [...]},
     "safety": {"margins_mm": {...}, "nerves": [...], "obstacles": [...]}}

An implant may give ``"axis"`` (a direction) and ``"length_mm"`` instead of
``"apex_mm"``.  Loading names the exact field and value that is wrong.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from planning import _fields as F
from planning.atomic import PUBLIC, atomic_write_json
from planning.errors import (
    DentnavError,
    FileAccessError,
    FileFormatError,
    GeometryError,
    InputError,
    PlanError,
    UnitsError,
)
from planning.fdi import ToothSite, parse_fdi
from planning.safety import SafetyReport, SafetyStructures, check
from planning.se3 import Array, as_array, frame_from_z

MM = F.MM
SCHEMA_VERSION = 1
KIND = "dentnav.implant_plan"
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


@dataclass(frozen=True)
class CTReference:
    """Which CT the plan's coordinates refer to: the DICOM series UID and/or a path
    (relative to the plan file)."""

    series_uid: str | None = None
    path: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {k: v for k, v in (("series_uid", self.series_uid), ("path", self.path)) if v}


def _check_fiducials(fids: Mapping[str, Any], what: str = "fiducials") -> dict[str, Array]:
    names = list(fids)
    expected = [f"PLM{i}" for i in range(1, len(names) + 1)]
    if len(names) < 3 or sorted(names, key=lambda s: (len(s), s)) != expected:
        raise PlanError(field=what, value=names, expected="names PLM1..PLMn, n ≥ 3")
    out = {name: np.asarray(fids[name], dtype=np.float64) for name in expected}
    pts = np.stack(list(out.values()))
    gaps = [np.linalg.norm(pts[i] - pts[j]) for i in range(len(pts)) for j in range(i)]
    if min(gaps) < 1.0 * MM:
        raise GeometryError(
            field=what,
            value=f"closest pair {min(gaps) / MM:.3f} mm apart",
            expected="fiducials at least 1 mm apart",
        )
    sv = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
    if sv[1] < 1.0 * MM:
        raise GeometryError(
            field=what,
            value=f"second singular value {sv[1] / MM:.3f} mm",
            expected="non-collinear fiducials (spread ≥ 1 mm off their line)",
        )
    return out


@dataclass(frozen=True)
class ImplantPlan:
    """Planned implants, stent fiducials ``PLM1..PLMn`` [m, ct] and safety structures."""

    implants: tuple[Implant, ...]
    fiducials: Mapping[str, Array]
    safety: SafetyStructures = field(default_factory=SafetyStructures)
    ct: CTReference = field(default_factory=CTReference)
    description: str = ""

    def __post_init__(self) -> None:
        implants = tuple(self.implants)
        if not implants or not all(isinstance(i, Implant) for i in implants):
            raise PlanError(
                field="implants", value=len(implants), expected="one or more Implant objects"
            )
        sites = [i.site for i in implants]
        dup = sorted({s for s in sites if sites.count(s) > 1})
        if dup:
            raise PlanError(
                field="implants",
                value=f"site {dup[0]} planned twice",
                expected="one implant per FDI site",
            )
        fids = {k: _coords(v, f"fiducials.{k}") for k, v in dict(self.fiducials).items()}
        object.__setattr__(self, "implants", implants)
        object.__setattr__(self, "fiducials", _check_fiducials(fids))

    # --- access ---------------------------------------------------------------------------

    @property
    def fiducial_names(self) -> tuple[str, ...]:
        return tuple(self.fiducials)

    def fiducial_points(self) -> Array:
        """(n, 3) array of PLM1..PLMn [m], ct."""
        return np.stack(list(self.fiducials.values()))

    def implant(self, site: int | None = None) -> Implant:
        """The implant at FDI ``site`` (the first implant when ``None``)."""
        if site is None:
            return self.implants[0]
        code = parse_fdi(site).code
        for imp in self.implants:
            if imp.site == code:
                return imp
        raise PlanError(
            field="site",
            value=site,
            expected="one of the planned sites " + ", ".join(str(i.site) for i in self.implants),
        )

    def T_ct_path(self, site: int | None = None) -> Array:
        return self.implant(site).T_ct_path

    def check(self) -> SafetyReport:
        """Clearances of every implant (see :func:`planning.safety.check`)."""
        return check(self)

    # --- files ----------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"schema_version": SCHEMA_VERSION, "kind": KIND, "units": "mm"}
        if self.description:
            out["description"] = self.description
        if self.ct.to_dict():
            out["ct"] = self.ct.to_dict()
        out["implants"] = [i.to_dict() for i in self.implants]
        out["fiducials_mm"] = {k: F.mm_list(v) for k, v in self.fiducials.items()}
        out["safety"] = self.safety.to_dict()
        return out

    @staticmethod
    def from_dict(d: Any) -> ImplantPlan:
        d = F.mapping(d, "")
        F.check_keys(
            d,
            "",
            ("schema_version", "kind", "units", "implants", "fiducials_mm"),
            ("description", "ct", "safety"),
        )
        version = d["schema_version"]
        if not isinstance(version, int) or isinstance(version, bool) or version < 1:
            raise FileFormatError(field="schema_version", value=repr(version), expected="1")
        if version > SCHEMA_VERSION:
            raise FileFormatError(
                "written by a newer dentnav",
                field="schema_version",
                value=version,
                expected=f"≤ {SCHEMA_VERSION}",
            )
        if d["kind"] != KIND:
            raise FileFormatError(field="kind", value=d["kind"], expected=repr(KIND))
        if d["units"] != "mm":
            raise UnitsError(field="units", value=d["units"], expected="'mm'")
        if not isinstance(d["implants"], list) or not d["implants"]:
            raise PlanError(field="implants", value=d["implants"], expected="a non-empty list")
        implants = tuple(
            Implant.from_dict(x, f"implants[{i}]") for i, x in enumerate(d["implants"])
        )
        fids_d = F.mapping(d["fiducials_mm"], "fiducials_mm")
        with _plan_errors():
            fids = {k: F.point_mm(v, f"fiducials_mm.{k}") for k, v in fids_d.items()}
            pts = np.stack(list(fids.values())) if fids else np.zeros((0, 3))
            spread_mm = float(np.ptp(pts, axis=0).max()) / MM if len(pts) else 0.0
            if 0 < spread_mm < 1.0 and spread_mm * 1000.0 >= 5.0:  # metres in a mm file
                raise UnitsError(
                    field="fiducials_mm",
                    value=f"spread {spread_mm:.4g} mm",
                    expected="coordinates in mm; the values look like metres",
                )
            safety = SafetyStructures.from_dict(d.get("safety", {}), "safety")
            ct_d = F.mapping(d.get("ct", {}), "ct")
            F.check_keys(ct_d, "ct", (), ("series_uid", "path"))
            ct = CTReference(
                *(F.text(ct_d[k], f"ct.{k}") if k in ct_d else None for k in ("series_uid", "path"))
            )
            desc = F.text(d.get("description", ""), "description", 4096)
            return ImplantPlan(implants, _check_fiducials(fids, "fiducials_mm"), safety, ct, desc)

    def save(self, path: str | os.PathLike[str], mode: int = PUBLIC) -> Path:
        """Write the plan as JSON atomically (temp file, fsync, rename)."""
        return atomic_write_json(path, self.to_dict(), mode)

    @staticmethod
    def load(path: str | os.PathLike[str]) -> ImplantPlan:
        """Read a plan file; errors name the field, the value and the file."""
        path = Path(path)
        try:
            raw = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise FileAccessError(f"cannot read plan {path}: {exc.strerror}") from None
        except UnicodeDecodeError:
            raise FileFormatError("not UTF-8 text", path=path) from None
        try:
            doc = json.loads(raw)
        except json.JSONDecodeError as exc:
            raise FileFormatError(
                f"not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})", path=path
            ) from None
        try:
            return ImplantPlan.from_dict(doc)
        except DentnavError as exc:
            raise _in_file(exc, path) from None


def _in_file(exc: DentnavError, path: Path) -> DentnavError:
    """The same error with the file named."""
    where = f"in {path}" + (f"; {exc.detail}" if exc.detail else "")
    if exc.field is None:
        new = type(exc)(f"{path}: {exc}")
    elif exc.value is None:
        new = type(exc)(where, field=exc.field, expected=exc.expected)
    else:
        new = type(exc)(where, field=exc.field, value=exc.value, expected=exc.expected)
    if isinstance(new, FileFormatError):
        new.path = path
    return new


def load_plan(path: str | os.PathLike[str]) -> ImplantPlan:
    """Shorthand for :meth:`ImplantPlan.load`."""
    return ImplantPlan.load(path)


def save_plan(plan: ImplantPlan, path: str | os.PathLike[str], mode: int = PUBLIC) -> Path:
    """Shorthand for :meth:`ImplantPlan.save`."""
    return plan.save(path, mode)
