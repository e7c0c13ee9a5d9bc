"""Safety structures of an implant plan and the clearance check.

Structures, in CT coordinates [m]:

* :class:`NerveCanal` — the inferior alveolar nerve canal as a polyline of its
  centre line with a radius;
* :class:`Obstacle` — a neighbouring root (``kind="root"``) or an existing implant
  (``kind="implant"``) as a cylinder (segment + radius) or a point (sphere of
  ``radius``, possibly 0).

Each planned implant occupies the *capsule* of its axis from the entry to the
deeper of implant length and drilling depth with the implant radius.  A capsule
contains the flat-ended cylinder, so the reported clearance is conservative (too
small by at most the radius near the ends, where a real drill tip is conical
anyway).  The clearance to a structure is the surface-to-surface distance::

    clearance = d(segment_implant, segment_structure) − r_implant − r_structure

with ``d`` the exact segment–segment distance (closest points, Ericson, *Real-Time
Collision Detection* §5.1.9); negative means the volumes overlap.  Margins default
to 2 mm to the nerve, 1.5 mm to roots and 3 mm between implants.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from planning import _fields as F
from planning.closest_points import ClosestPoints, segment_polyline, segment_segment
from planning.errors import GeometryError, InputError, PlanError, UnsafePlanError
from planning.safety_margins import Margins
from planning.safety_report import Clearance, SafetyReport
from planning.se3 import Array, as_array

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Mapping, Sequence

    from planning.implant import Implant


class ImplantPlan(Protocol):
    """What the clearance check reads of a plan (:class:`planning.plan.ImplantPlan`): this
    module sits below ``planning.plan``, which imports it, so it names the shape only."""

    @property
    def implants(self) -> Sequence[Implant]: ...

    @property
    def safety(self) -> SafetyStructures: ...

    @property
    def fiducials(self) -> Mapping[str, Array]: ...


log = logging.getLogger(__name__)
MM = F.MM
#: An implant entry farther than this [m] from every fiducial is not in the fiducials' CT.
MAX_IMPLANT_TO_FIDUCIAL = 150 * MM


# --- structures ----------------------------------------------------------------------------


@dataclass(frozen=True)
class NerveCanal:
    """A nerve canal: centre-line polyline ``points`` (N ≥ 2, [m], ct) and ``radius`` [m]."""

    name: str
    points: Array
    radius: float = 1.2 * MM

    def __post_init__(self) -> None:
        pts = as_array(self.points, (None, 3), f"nerve '{self.name}'.points")
        if len(pts) < 2 or float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))) < 0.1 * MM:
            raise GeometryError(
                field=f"nerve '{self.name}'.points",
                value=f"{len(pts)} points",
                expected="a polyline of ≥ 2 points at least 0.1 mm long",
            )
        if np.max(np.abs(pts)) > 2.0:
            raise InputError(
                field=f"nerve '{self.name}'.points",
                value=pts,
                expected="CT coordinates in metres (|x| ≤ 2 m)",
            )
        object.__setattr__(self, "points", pts)
        F.size_m(self.radius, f"nerve '{self.name}'.radius", 0.3 * MM, 5 * MM, "a canal radius")

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "points_mm": [F.mm_list(p) for p in self.points],
            "radius_mm": F.mm(self.radius),
        }

    @staticmethod
    def from_dict(d: Any, path: str) -> NerveCanal:
        d = F.mapping(d, path)
        F.check_keys(d, path, ("points_mm", "radius_mm"), ("name",))
        name = F.text(d.get("name", "nerve"), F.join(path, "name"), 64)
        pts = F.points_mm(d["points_mm"], F.join(path, "points_mm"), 2)
        radius = F.size_mm(d["radius_mm"], F.join(path, "radius_mm"), 0.3 * MM, 5 * MM)
        return NerveCanal(name, pts, radius)


@dataclass(frozen=True)
class Obstacle:
    """A neighbouring root (``kind="root"``) or existing implant (``kind="implant"``):
    segment ``start``–``end`` [m] with ``radius`` [m]; ``end=None`` makes it a point."""

    name: str
    kind: str
    start: Array
    end: Array | None = None
    radius: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ("root", "implant"):
            raise InputError(
                field=f"obstacle '{self.name}'.kind",
                value=self.kind,
                expected="'root' or 'implant'",
            )
        start = as_array(self.start, (3,), f"obstacle '{self.name}'.start")
        end = start if self.end is None else as_array(self.end, (3,), f"obstacle '{self.name}'.end")
        if max(np.max(np.abs(start)), np.max(np.abs(end))) > 2.0:
            raise InputError(
                field=f"obstacle '{self.name}'",
                value=np.stack([start, end]),
                expected="CT coordinates in metres (|x| ≤ 2 m)",
            )
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "end", end)
        F.size_m(self.radius, f"obstacle '{self.name}'.radius", 0.0, 6 * MM, "a radius")

    @property
    def is_point(self) -> bool:
        return bool(np.allclose(self.start, self.end))

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "name": self.name,
            "kind": self.kind,
            "start_mm": F.mm_list(self.start),
        }
        if not self.is_point:
            out["end_mm"] = F.mm_list(self.end)
        out["radius_mm"] = F.mm(self.radius)
        return out

    @staticmethod
    def from_dict(d: Any, path: str) -> Obstacle:
        d = F.mapping(d, path)
        F.check_keys(d, path, ("kind", "start_mm", "radius_mm"), ("name", "end_mm"))
        kind = d["kind"]
        if kind not in ("root", "implant"):
            raise InputError(field=F.join(path, "kind"), value=kind, expected="'root' or 'implant'")
        end = F.point_mm(d["end_mm"], F.join(path, "end_mm")) if "end_mm" in d else None
        return Obstacle(
            F.text(d.get("name", kind), F.join(path, "name"), 64),
            kind,
            F.point_mm(d["start_mm"], F.join(path, "start_mm")),
            end,
            F.size_mm(d["radius_mm"], F.join(path, "radius_mm"), 0.0, 6 * MM),
        )


@dataclass(frozen=True)
class SafetyStructures:
    """Everything a plan must keep clear of, with the margins."""

    nerves: tuple[NerveCanal, ...] = ()
    obstacles: tuple[Obstacle, ...] = ()
    margins: Margins = field(default_factory=Margins)

    def to_dict(self) -> dict[str, Any]:
        return {
            "margins_mm": self.margins.to_dict(),
            "nerves": [n.to_dict() for n in self.nerves],
            "obstacles": [o.to_dict() for o in self.obstacles],
        }

    @staticmethod
    def from_dict(d: Any, path: str = "safety") -> SafetyStructures:
        d = F.mapping(d, path)
        F.check_keys(d, path, (), ("margins_mm", "nerves", "obstacles"))
        margins = Margins.from_dict(d.get("margins_mm", {}), F.join(path, "margins_mm"))
        nerves, obstacles = d.get("nerves", []), d.get("obstacles", [])
        for key, val in (("nerves", nerves), ("obstacles", obstacles)):
            if not isinstance(val, list):
                raise InputError(
                    field=F.join(path, key), value=type(val).__name__, expected="a list"
                )
        return SafetyStructures(
            tuple(
                NerveCanal.from_dict(n, F.join(F.join(path, "nerves"), i))
                for i, n in enumerate(nerves)
            ),
            tuple(
                Obstacle.from_dict(o, F.join(F.join(path, "obstacles"), i))
                for i, o in enumerate(obstacles)
            ),
            margins,
        )


# --- the check -----------------------------------------------------------------------------


def _capsule(implant: Implant) -> tuple[Array, Array, float]:
    depth = max(implant.length, implant.drill_depth)
    return implant.entry, implant.entry + depth * implant.axis, implant.diameter / 2.0


def _clearance(
    implant: Implant, name: str, kind: str, cp: ClosestPoints, r_other: float, margin: float
) -> Clearance:
    _, _, r = _capsule(implant)
    depth = float((cp.c1 - implant.entry) @ implant.axis)
    return Clearance(
        str(implant.site), name, kind, cp.distance - r - r_other, margin, cp.c1, cp.c2, depth
    )


def _placement(plan: ImplantPlan, ct: CTBounds | None) -> list[str]:
    """Implants that cannot be where the plan puts them (see :class:`SafetyReport`)."""
    out: list[str] = []
    fids = np.stack([np.asarray(v, dtype=np.float64) for v in plan.fiducials.values()])
    names = list(plan.fiducials)
    for imp in plan.implants:
        p, q, _ = _capsule(imp)
        if ct is not None:
            inside = np.asarray(ct.contains(np.stack([p, q])), dtype=bool)
            outside = [
                f"{name} {_mm3(point)} mm"
                for name, point, ok in (("entry", p, inside[0]), ("drill end", q, inside[1]))
                if not ok
            ]
            if outside:
                out.append(
                    f"implant {imp.site}: {' and '.join(outside)} "
                    f"{'lies' if len(outside) == 1 else 'lie'} outside the CT volume"
                    f" {_bounds_mm(ct)}"
                )
                continue
        d = np.linalg.norm(fids - p, axis=1)
        k = int(np.argmin(d))
        if d[k] > MAX_IMPLANT_TO_FIDUCIAL:
            out.append(
                f"implant {imp.site}: entry {d[k] / MM:.1f} mm from the nearest fiducial "
                f"{names[k]} (a jaw is < {MAX_IMPLANT_TO_FIDUCIAL / MM:.0f} mm across): "
                "not in the fiducials' CT"
            )
    return out


def _mm3(p: Array) -> str:
    return "(" + ", ".join(f"{v / MM:.1f}" for v in p) + ")"


def _bounds_mm(ct: CTBounds) -> str:
    corners = getattr(ct, "dims", None)
    if corners is None or not hasattr(ct, "voxel_to_ct"):
        return ""
    hi = np.asarray(corners, dtype=np.float64) - 1.0
    box = np.array([[i, j, k] for i in (0, hi[0]) for j in (0, hi[1]) for k in (0, hi[2])])
    pts = np.asarray(ct.voxel_to_ct(box))
    lo, up = pts.min(axis=0) / MM, pts.max(axis=0) / MM
    return "(" + ", ".join(f"{a:.1f}…{b:.1f}" for a, b in zip(lo, up)) + " mm)"


class CTBounds(Protocol):
    """What :func:`check` needs of a CT: whether ct points [m] lie inside it
    (:class:`planning.ct.CTVolume` is one)."""

    def contains(self, p_ct: ArrayLike) -> Any: ...


def check(
    plan: ImplantPlan, margins: Margins | None = None, ct: CTBounds | None = None
) -> SafetyReport:
    """All clearances of ``plan``: each implant to each nerve canal, each obstacle and each
    other planned implant, against ``margins`` (default: the plan's own); what could not
    be checked; and each implant's placement: inside ``ct`` (a
    :class:`planning.ct.CTVolume`) when given, and within
    :data:`MAX_IMPLANT_TO_FIDUCIAL` of a fiducial."""
    structures: SafetyStructures = plan.safety
    margins = margins or structures.margins
    out: list[Clearance] = []
    unchecked: list[str] = []
    implants = list(plan.implants)
    for i, imp in enumerate(implants):
        p, q, _ = _capsule(imp)
        for nerve in structures.nerves:
            cp = segment_polyline(p, q, nerve.points)
            out.append(_clearance(imp, nerve.name, "nerve", cp, nerve.radius, margins.nerve))
        for ob in structures.obstacles:
            cp = segment_segment(p, q, ob.start, ob.end)
            out.append(_clearance(imp, ob.name, ob.kind, cp, ob.radius, margins.for_kind(ob.kind)))
        for other in implants[i + 1 :]:
            p2, q2, r2 = _capsule(other)
            cp = segment_segment(p, q, p2, q2)
            out.append(_clearance(imp, f"planned {other.site}", "implant", cp, r2, margins.implant))
        site = imp.fdi
        if site.is_mandibular and site.is_posterior and not structures.nerves:
            unchecked.append(
                f"implant {imp.site}: mandibular posterior site but the plan has no "
                "nerve canal; nerve clearance not checked"
            )
    if not structures.nerves and not structures.obstacles:
        unchecked.insert(
            0,
            "the plan has no safety structures (nerve canal, roots, existing implants); "
            + (
                "only the clearances between planned implants checked"
                if len(implants) > 1
                else "no clearance checked"
            ),
        )
    return SafetyReport(
        tuple(out), margins, (), unchecked=tuple(unchecked), placement=tuple(_placement(plan, ct))
    )


def require_safe(
    plan: ImplantPlan,
    override: bool = False,
    margins: Margins | None = None,
    ct: CTBounds | None = None,
) -> SafetyReport:
    """The safety report of ``plan`` (see :func:`check`).

    Raises :class:`PlanError` when an implant is out of place (outside ``ct``, far from
    every fiducial; no override accepts that) and :class:`UnsafePlanError` when a
    clearance is below its margin or the check is incomplete, unless ``override`` is
    given explicitly (then the report is marked ``overridden`` and a warning logged)."""
    report = check(plan, margins, ct)
    if report.placement:
        raise PlanError(
            "; ".join(report.placement),
            field="implant placement",
            expected="every implant inside the CT and near the fiducials",
        )
    if report.safe:
        return report
    if override:
        what = (
            f"{len(report.violations)} clearance(s) below margin, worst "
            + min(report.violations, key=lambda c: c.distance - c.margin).describe()
            if report.violations
            else "safety incomplete: " + "; ".join(report.unchecked)
        )
        log.warning("plan accepted by explicit override: %s", what)
        return dataclasses.replace(report, overridden=True)
    if not report.violations:
        raise UnsafePlanError(
            "; ".join(report.unchecked) + "; refusing the plan without an explicit override",
            field="plan safety",
            value="incomplete",
            expected="every clearance checked",
        )
    worst = min(report.violations, key=lambda c: c.distance - c.margin)
    others = len(report.violations) - 1
    raise UnsafePlanError(
        (f"{others} more clearance(s) below margin; " if others else "")
        + "refusing the plan without an explicit override",
        field=f"implant {worst.implant} ↔ {worst.kind} '{worst.structure}' clearance",
        value=f"{worst.distance / MM:.2f} mm",
        expected=f"≥ {worst.margin / MM:.2f} mm",
    )
