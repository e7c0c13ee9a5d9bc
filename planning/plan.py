"""The implant plan: planned implants, stent fiducials and safety structures in CT coordinates.

An :class:`~planning.implant.Implant` (see :mod:`planning.implant`; re-exported here) is
one planned implant with its path frame ``T_ct_path``.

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
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from planning import _fields as F
from planning.atomic import PUBLIC, atomic_write_json
from planning.errors import (
    DentnavError,
    FileAccessError,
    FileFormatError,
    GeometryError,
    PlanError,
    UnitsError,
)
from planning.fdi import parse_fdi
from planning.implant import DIAMETER_RANGE as DIAMETER_RANGE  # re-exported
from planning.implant import DRILL_EXTRA as DRILL_EXTRA  # re-exported
from planning.implant import LENGTH_RANGE as LENGTH_RANGE  # re-exported
from planning.implant import MAX_COORD as MAX_COORD  # re-exported
from planning.implant import PATH_HINT as PATH_HINT  # re-exported
from planning.implant import Implant, _coords, _plan_errors
from planning.safety import CTBounds, SafetyStructures, check
from planning.safety_report import SafetyReport
from planning.se3 import Array

MM = F.MM
SCHEMA_VERSION = 1
KIND = "dentnav.implant_plan"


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

    def check(self, ct: CTBounds | None = None) -> SafetyReport:
        """Clearances of every implant, what was not checked and, with ``ct`` (a
        :class:`planning.ct.CTVolume`), whether the implants lie inside the CT (see
        :func:`planning.safety.check`)."""
        return check(self, None, ct)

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
