"""Outcome of a drilling: deviations of the drilled hole from the planned implant axis.

Measured the way clinical accuracy studies compare a placed implant with its plan (entry /
coronal deviation, apex deviation, angular deviation, depth deviation — e.g. Block et al.
2017 for dynamic navigation, Tao et al. 2022 for robots), from the *true* tip path in the
jaw (``ct``) frame, for freehand and robot-held drilling alike.

The hole is the swept tip path ``p_k`` (N, 3) [m, ct]:

* **entry** — where the path crosses the bone surface.  With the CT: the first sample whose
  HU is ≥ ``bone_hu`` (the "first sample inside bone") of the stay in bone that reaches the
  apex — a shallow poke that leaves the bone again before the drilling (a freehand hand
  hovering at the entry) is not the hole, while dips below the threshold shorter than 1 mm
  of path (CT noise in cancellous bone) are not exits — then refined to the
  edge: the CT is profiled along the local path direction around that sample and the entry
  is where the profile crosses half-way between the soft-tissue level before it and the
  bone level after it (the 50 % edge of a blurred step — a fixed 300 HU threshold would put
  the surface ~0.3 mm outside the cortex on a 0.6-voxel blur).  Without a CT: where the path
  crosses the plane through the planned entry perpendicular to the planned axis (the last
  crossing before the apex, likewise).
  Linear interpolation between samples either way.
* **apex** — the deepest sample along the planned axis: ``argmax_k (p_k − e)·a`` with ``e``
  the planned entry and ``a`` the planned axis (unit, entry → apex).
* hole axis = entry → apex; **angle** = angle between hole axis and ``a``.
* deviations: ``entry = ‖entry − e‖``, ``apex = ‖apex − drill_end‖`` (``drill_end = e +
  D·a``, ``D`` the planned drilling depth), ``depth = (apex − e)·a − D`` (signed: > 0 too
  deep); ``lateral_entry`` / ``lateral_apex`` are the components perpendicular to ``a``.
* **depth-stop violation**: the true depth ``(apex − e)·a`` beyond ``D + 0.2 mm``
  (:data:`DEPTH_STOP_TOLERANCE`); :func:`summarize` reports the deepest hole as
  ``depth_signed_mm_max`` beside the count, so a hole inside the allowance stays visible.

:func:`summarize` turns many deviations into the campaign figures (mm, degrees): mean, SD,
95th percentile and max of each, and the count of depth-stop violations.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from planning.ct import CTVolume
from planning.errors import GeometryError, InputError, ShapeError, UnitsError
from planning.plan import Implant
from planning.se3 import Array, angle_between

#: A true depth beyond the plan by more than this [m] violates the depth stop.  Source: the
#: goals of issues 13 and 14 ("no depth overshoot beyond 0.2 mm"; ``depth_stop_violations``
#: counts overshoots > 0.2 mm), the one definition for the accuracy and the fault campaigns
#: (before 20d60e3 the accuracy campaign counted > 0.1 mm while the fault campaign and the
#: goals used 0.2 mm: one hole of +0.14 mm was a violation in one and not the other).
DEPTH_STOP_TOLERANCE = 0.2e-3
#: Default HU at and above which a sample is bone (cancellous bone of the phantom: 350 HU).
BONE_HU = 300.0
#: Dips below ``bone_hu`` shorter than this [m] of path are noise, not an exit from bone.
BONE_GAP = 1.0e-3
#: Half-length [m] of the CT profile used to refine the entry to the bone edge.
EDGE_PROFILE = 2.0e-3
#: Step [m] of that profile.
EDGE_STEP = 0.02e-3
#: Largest plausible |coordinate| [m]; beyond it millimetres were probably given.
MAX_COORD = 2.0

#: The figures of :func:`summarize`, in file units.
METRICS = ("entry_mm", "apex_mm", "angle_deg", "depth_mm")
STATS = ("mean", "sd", "p95", "max")


class HoleDeviation(NamedTuple):
    """Deviations of one drilled hole from its plan (module docstring) [m], [rad].

    entry, apex: distances of the hole's entry / apex from the planned entry / drill end.
    angle: between the hole axis and the planned axis.
    depth: achieved − planned depth along the planned axis (signed, > 0 = too deep).
    lateral_entry, lateral_apex: the entry / apex offsets perpendicular to the planned axis.
    depth_stop_violation: the true depth exceeds the plan by more than ``depth_tolerance``.
    entry_point, apex_point: the hole's entry and apex in ct [m].
    achieved_depth, planned_depth: ``(apex − e)·a`` and ``D`` [m].
    """

    entry: float
    apex: float
    angle: float
    depth: float
    lateral_entry: float
    lateral_apex: float
    depth_stop_violation: bool
    entry_point: Array
    apex_point: Array
    achieved_depth: float
    planned_depth: float

    def to_dict(self) -> dict[str, Any]:
        """The deviations in file units (mm, degrees)."""
        return {
            "entry_mm": self.entry * 1e3,
            "apex_mm": self.apex * 1e3,
            "angle_deg": math.degrees(self.angle),
            "depth_mm": self.depth * 1e3,
            "lateral_entry_mm": self.lateral_entry * 1e3,
            "lateral_apex_mm": self.lateral_apex * 1e3,
            "depth_stop_violation": bool(self.depth_stop_violation),
            "achieved_depth_mm": self.achieved_depth * 1e3,
            "planned_depth_mm": self.planned_depth * 1e3,
        }


def _path(tip_path_ct: ArrayLike) -> Array:
    arr = np.asarray(tip_path_ct, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 2:
        raise ShapeError(
            field="tip_path_ct",
            value=f"shape {arr.shape}",
            expected="(N, 3) tip positions [m, ct] with N ≥ 2",
        )
    if not np.all(np.isfinite(arr)):
        bad = int(np.argmax(~np.all(np.isfinite(arr), axis=1)))
        raise ShapeError(
            field=f"tip_path_ct[{bad}]", value=arr[bad], expected="finite coordinates (no NaN)"
        )
    far = float(np.abs(arr).max())
    if far > MAX_COORD:
        raise UnitsError(
            field="tip_path_ct",
            value=f"coordinate {far:.4g}",
            expected=f"metres (|x| ≤ {MAX_COORD:g} m); were millimetres given?",
        )
    return arr


def _at(path: Array, s: float) -> Array:
    """The path point at fractional index ``s`` (linear between samples)."""
    k = min(math.floor(s), len(path) - 2)
    f = s - k
    return (1.0 - f) * path[k] + f * path[k + 1]


def _local_direction(path: Array, k: int, axis: Array, span: float = 1.0e-3) -> Array:
    """Unit direction of the path around sample ``k`` over ~``span`` [m] each side."""
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    lo = int(np.searchsorted(arc, arc[k] - span))
    hi = min(int(np.searchsorted(arc, arc[k] + span)), len(path) - 1)
    d = path[hi] - path[lo]
    n = float(np.linalg.norm(d))
    if n < 0.25 * span or float(d @ axis) <= 0.0:
        return axis
    return d / n


def _close_gaps(path: Array, inside: np.ndarray, gap: float) -> np.ndarray:
    """``inside`` with runs of outside samples shorter than ``gap`` [m] of path (between two
    inside samples) filled: CT noise in cancellous bone near the threshold is not an exit."""
    out = inside.copy()
    idx = np.flatnonzero(inside)
    if len(idx) < 2:
        return out
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    for a, b in itertools.pairwise(idx):
        if b - a > 1 and arc[b] - arc[a] < gap:
            out[a:b] = True
    return out


def _final_entry(inside: np.ndarray, k_apex: int) -> int | None:
    """Index of the first sample of the last run of ``inside`` samples that reaches the
    apex sample ``k_apex`` (earlier shallow pokes that leave the bone again are not the
    hole); ``None`` when the apex is not inside or the run starts at sample 0."""
    if not inside[k_apex]:
        return None
    k = k_apex
    while k > 0 and inside[k - 1]:
        k -= 1
    return k if k > 0 else None


def _entry_from_ct(
    path: Array, implant: Implant, volume: CTVolume, bone_hu: float, k_apex: int
) -> Array:
    hu = volume.sample(path).astype(np.float64)
    inside = _close_gaps(path, hu >= bone_hu, BONE_GAP)
    if not inside.any():
        raise GeometryError(
            field="tip_path_ct",
            value=f"{len(path)} samples, max {hu.max():.0f} HU",
            expected=f"a path that enters bone (≥ {bone_hu:g} HU)",
        )
    k = _final_entry(inside, k_apex)
    if k is None:
        where = "starts inside" if inside[0] else "has its deepest point outside"
        raise GeometryError(
            field="tip_path_ct",
            value=f"a path that {where} bone",
            expected="a path that starts outside bone and drills into it",
        )
    # First sample inside bone (the contract), then the 50 % edge along the local direction.
    d = _local_direction(path, k, implant.axis)
    s = np.arange(-EDGE_PROFILE, EDGE_PROFILE + EDGE_STEP / 2, EDGE_STEP)
    prof = volume.sample(path[k][None, :] + s[:, None] * d[None, :]).astype(np.float64)
    zero = int(np.argmin(np.abs(s)))
    h_out = float(np.median(prof[: zero // 2]))
    h_in = float(np.percentile(prof[zero:], 90))
    level = max(0.5 * (h_out + h_in), h_out + 1.0)
    j = zero
    if prof[j] >= level:  # the edge is behind: walk back to the last sample below it
        while j > 0 and prof[j] >= level:
            j -= 1
    else:  # the edge is ahead
        while j < len(prof) - 2 and prof[j + 1] < level:
            j += 1
    if prof[j] >= level or prof[j + 1] < level:  # no edge in the profile: interpolate HU
        a, b = float(hu[k - 1]), float(hu[k])
        return _at(path, k - 1 + (bone_hu - a) / (b - a))
    f = (level - prof[j]) / (prof[j + 1] - prof[j])
    return path[k] + (s[j] + f * EDGE_STEP) * d


def _entry_from_plane(path: Array, implant: Implant, k_apex: int) -> Array:
    z = (path - implant.entry) @ implant.axis
    k = _final_entry(z >= 0.0, k_apex)
    if k is None:
        raise GeometryError(
            field="tip_path_ct",
            value=f"depth {z[0] * 1e3:.3f} mm at the start, deepest {z.max() * 1e3:.3f} mm",
            expected="a path that starts above the planned entry plane and crosses it",
        )
    a, b = float(z[k - 1]), float(z[k])
    return _at(path, k - 1 + (0.0 - a) / (b - a))


def measure_hole(
    tip_path_ct: ArrayLike,
    implant: Implant,
    volume: CTVolume | None = None,
    bone_hu: float = BONE_HU,
    *,
    depth_tolerance: float = DEPTH_STOP_TOLERANCE,
) -> HoleDeviation:
    """Deviations of the hole swept by ``tip_path_ct`` (N, 3) [m, ct, in time order] from
    ``implant`` (module docstring).  ``volume``: the CT for the bone surface (without it the
    entry is on the plane of the planned entry); ``bone_hu``: bone threshold [HU];
    ``depth_tolerance`` [m]: the depth-stop allowance
    (:data:`DEPTH_STOP_TOLERANCE`, 0.2 mm).

    Raises :class:`ShapeError` / :class:`UnitsError` for a malformed path and
    :class:`GeometryError` when the path does not enter the bone (or the entry plane), starts
    inside it, or has no depth beyond its entry.
    """
    path = _path(tip_path_ct)
    if not isinstance(implant, Implant):
        raise InputError(field="implant", value=type(implant).__name__, expected="an Implant")
    if volume is not None and not isinstance(volume, CTVolume):
        raise InputError(field="volume", value=type(volume).__name__, expected="a CTVolume")
    if not math.isfinite(bone_hu):
        raise InputError(field="bone_hu", value=bone_hu, expected="a finite HU threshold")
    if not (math.isfinite(depth_tolerance) and depth_tolerance >= 0):
        raise InputError(field="depth_tolerance", value=depth_tolerance, expected="≥ 0 m")
    e, a, D = implant.entry, implant.axis, float(implant.drill_depth)
    z = (path - e) @ a
    k_apex = int(np.argmax(z))
    apex = path[k_apex].copy()
    entry = _entry_from_plane(path, implant, k_apex) if volume is None else (
        _entry_from_ct(path, implant, volume, bone_hu, k_apex)
    )  # fmt: skip
    hole = apex - entry
    length = float(np.linalg.norm(hole))
    if length < 1e-5 or float(hole @ a) <= 0.0:
        raise GeometryError(
            field="tip_path_ct",
            value=f"hole {length * 1e3:.3f} mm long",
            expected="a path that drills beyond its entry (≥ 0.01 mm along the planned axis)",
        )
    achieved = float((apex - e) @ a)

    def lateral(v: Array) -> float:
        return float(np.linalg.norm(v - (v @ a) * a))

    return HoleDeviation(
        entry=float(np.linalg.norm(entry - e)),
        apex=float(np.linalg.norm(apex - implant.drill_end)),
        angle=angle_between(hole, a),
        depth=achieved - D,
        lateral_entry=lateral(entry - e),
        lateral_apex=lateral(apex - e),
        depth_stop_violation=bool(achieved > D + depth_tolerance),
        entry_point=entry,
        apex_point=apex,
        achieved_depth=achieved,
        planned_depth=D,
    )


def _stats(values: Array) -> dict[str, float]:
    return {
        "mean": float(np.mean(values)),
        "sd": float(np.std(values, ddof=1)) if len(values) > 1 else 0.0,
        "p95": float(np.percentile(values, 95)),
        "max": float(np.max(values)),
    }


def summarize(deviations: Sequence[HoleDeviation]) -> dict[str, Any]:
    """Campaign figures (mm, degrees): ``entry_mm_mean``, ``entry_mm_sd``, ``entry_mm_p95``,
    ``entry_mm_max``, likewise ``apex_mm_*``, ``angle_deg_*``, ``depth_mm_*`` (of |depth|),
    ``depth_signed_mm_mean``, ``depth_signed_mm_max`` (the deepest hole past the plan: > 0
    too deep), ``depth_stop_violations`` (count) and ``trials``.  SD is the
    sample SD (0 for one trial); p95 by linear interpolation."""
    devs = list(deviations)
    if not devs:
        raise InputError(field="deviations", value="empty", expected="at least one HoleDeviation")
    for i, d in enumerate(devs):
        if not isinstance(d, HoleDeviation):
            raise InputError(
                field=f"deviations[{i}]", value=type(d).__name__, expected="a HoleDeviation"
            )
    columns = {
        "entry_mm": np.array([d.entry for d in devs]) * 1e3,
        "apex_mm": np.array([d.apex for d in devs]) * 1e3,
        "angle_deg": np.degrees([d.angle for d in devs]),
        "depth_mm": np.abs([d.depth for d in devs]) * 1e3,
    }
    out: dict[str, Any] = {}
    for name in METRICS:
        for stat, value in _stats(np.asarray(columns[name], dtype=np.float64)).items():
            out[f"{name}_{stat}"] = value
    out["depth_signed_mm_mean"] = float(np.mean([d.depth for d in devs]) * 1e3)
    out["depth_signed_mm_max"] = float(np.max([d.depth for d in devs]) * 1e3)
    out["depth_stop_violations"] = int(sum(d.depth_stop_violation for d in devs))
    out["trials"] = len(devs)
    return out


__all__ = [
    "BONE_HU",
    "DEPTH_STOP_TOLERANCE",
    "METRICS",
    "STATS",
    "HoleDeviation",
    "measure_hole",
    "summarize",
]
