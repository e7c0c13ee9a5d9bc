"""Measuring a trial from the truth: the tip path, the axes each chain estimated, the budget.

:class:`TruthRecorder` keeps, tick by tick, what the simulation knows and the controller does
not — the jaw's TRUE pose and the tip from the measured joints — and, at every new camera
frame while aligning or drilling, the planned entry and drill end each tracking chain
estimated (:class:`AxisRecord`, in the TRUE ct frame).  :func:`error_budget` decomposes the
drilled hole's deviation over those records (pure: data in, figures out).

At every new camera frame of the drilling loop with fresh tracking (:meth:`TruthRecorder.guidance`)
it also keeps the tip the controller serves against the TRUE tip, both in the planned path
frame, with the served tip's predicted uncertainty (:class:`GuidanceRecord`);
:func:`display_figures` gives the robot's display error and 95 % coverage from them.
Units: m, s.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from navigation.guidance.uncertainty import TipUncertainty
from planning.outcome import HoleDeviation
from planning.plan import Implant
from planning.se3 import Array, angle_between, invert
from robot.loop import TickLog
from robot.supervisor import State
from robot.tracked_axis import TrackedAxis

#: The error-budget chains: name → which calibrated values are replaced by the truth.
BUDGET_CHAINS = {
    "true_registration": ("registration",),
    "true_handeye": ("handeye",),
    "tracking_only": ("registration", "handeye"),
}

#: States in which the chains' axes are recorded.
_RECORDED = (State.DRILL, State.DWELL, State.ALIGN)


class AxisRecord(NamedTuple):
    """One chain's estimate at time ``t`` [s]: the planned entry and drill end [m, ct]."""

    t: float
    entry: Array
    apex: Array


class GuidanceRecord(NamedTuple):
    """One guidance frame at ``t`` [s]: the tip the controller serves and the TRUE tip, both in
    the planned ``path`` frame [m], and the served tip's predicted uncertainty (or ``None``)."""

    t: float
    served: Array
    true: Array
    uncertainty: TipUncertainty | None


class TruthRecorder:
    """The ticks, the TRUE tip path in ct and the chains' axes (module docstring).

    Args:
        T_jaw_ct: the ct frame on the jaw (the phantom's site).
        planned_depth: the drill depth [m] (the recorded apex is ``entry + depth · z``).
    """

    def __init__(self, T_jaw_ct: Array, planned_depth: float) -> None:
        self.T_jaw_ct = T_jaw_ct
        self.planned_depth = planned_depth
        self.logs: list[TickLog] = []
        self.records: dict[str, list[AxisRecord]] = {}
        self._truth: list[tuple[Array, Array]] = []  # (T_base_jaw, p_base_tip) per tick
        self._tip_ct: Array | None = None
        self._frames_seen = 0
        self.guidance_records: list[GuidanceRecord] = []
        self.kinematic: list[Array] = []  # the controller model's tip per tick [m, base]

    def tick(
        self,
        lg: TickLog,
        T_base_jaw: Array,
        p_base_tip: Array,
        tracked: TrackedAxis,
        p_kinematic: Array | None = None,
    ) -> None:
        """Record one tick: its log, the TRUE jaw pose at its time and the tip [m, base] at the
        measured joints (and ``p_kinematic``, the controller model's tip, not truth: the
        clock-offset estimate's joint log); on a new camera frame (align / drill / dwell)
        every chain's axis."""
        self.logs.append(lg)
        if p_kinematic is not None:
            self.kinematic.append(np.array(p_kinematic, dtype=float))
        self._truth.append((T_base_jaw, np.array(p_base_tip)))
        self._tip_ct = None
        if tracked.frames != self._frames_seen and lg.state in _RECORDED:
            self._frames_seen = tracked.frames
            self._record(tracked, lg.t, invert(T_base_jaw @ self.T_jaw_ct))

    def guidance(
        self,
        t: float,
        T_base_path: Array,
        p_base_served: Array,
        T_base_jaw: Array,
        p_base_tip: Array,
        T_ct_path: Array,
        uncertainty: TipUncertainty | None = None,
    ) -> GuidanceRecord:
        """Record one guidance frame: the served tip ``p_base_served`` [m, base] on the axis
        the controller was given ``T_base_path``, against the TRUE tip ``p_base_tip`` with the
        TRUE jaw ``T_base_jaw`` and the plan ``T_ct_path``."""
        served = (invert(T_base_path) @ np.append(p_base_served, 1.0))[:3]
        T_path_base = invert(T_base_jaw @ self.T_jaw_ct @ T_ct_path)
        true = (T_path_base @ np.append(p_base_tip, 1.0))[:3]
        rec = GuidanceRecord(t, served, true, uncertainty)
        self.guidance_records.append(rec)
        return rec

    def _record(self, tracked: TrackedAxis, t: float, T_ct_base: Array) -> None:
        D = self.planned_depth
        for name in (None, *tracked.diagnostics):
            T = tracked.axis(t, name)
            if T is None:
                continue
            T = T_ct_base @ T
            e, z = T[:3, 3], T[:3, 2]
            self.records.setdefault(name or "used", []).append(AxisRecord(t, e, e + D * z))

    @property
    def times(self) -> Array:
        """The ticks' times [s] (N,)."""
        return np.array([lg.t for lg in self.logs])

    @property
    def tip_ct(self) -> Array:
        """The TRUE tip path [m] in ct, one row per tick (N, 3)."""
        if self._tip_ct is None:
            if not self._truth:
                return np.zeros((0, 3))
            J = np.array([T for T, _ in self._truth]) @ self.T_jaw_ct  # T_base_ct
            p = np.array([q for _, q in self._truth])
            d = p - J[:, :3, 3]
            self._tip_ct = np.einsum("nji,nj->ni", J[:, :3, :3], d)  # Rᵀ (p − o)
        return self._tip_ct

    def hole_path(self) -> Array | None:
        """The TRUE tip path in ct from the first align tick on (the tip outside bone)."""
        first = next((i for i, lg in enumerate(self.logs) if lg.state is State.ALIGN), None)
        if first is None:
            return None
        return self.tip_ct[first:]


def display_figures(records: list[GuidanceRecord]) -> dict[str, float | bool | None]:
    """The served tip against the TRUE tip over ``records`` (mm): the mean and 95th percentile
    of the 3-D error, the fraction of frames with a prediction whose error lies inside the
    predicted 95 % ellipsoid (``coverage_95_frames``), whether it did at the entry (the first
    frame whose TRUE tip reached the planned entry plane; ``entry_covered``, ``None`` if none
    did), the mean predicted RMS, and every frame's error (``errors_mm``, for pooling)."""
    if not records:
        return {}
    err = np.array([np.linalg.norm(r.served - r.true) for r in records])
    pred = [r for r in records if r.uncertainty is not None]
    inside = [r.uncertainty.contains(r.served - r.true) for r in pred]
    entry = next((r for r in pred if r.true[2] >= 0.0), None)
    return {
        "display_error_mm_mean": float(err.mean() * 1e3),
        "display_error_mm_p95": float(np.percentile(err, 95) * 1e3),
        "coverage_95_frames": float(np.mean(inside)) if inside else math.nan,
        "entry_covered": None if entry is None else bool(
            entry.uncertainty.contains(entry.served - entry.true)
        ),
        "entry_error_mm": None if entry is None else float(
            np.linalg.norm(entry.served - entry.true) * 1e3
        ),
        "entry": None if entry is None else _entry_figures(entry),
        "predicted_rms_mm_mean": float(np.mean([r.uncertainty.rms for r in pred]) * 1e3)
        if pred else math.nan,
        "frames": len(records),
        "errors_mm": [float(v * 1e3) for v in err],
    }  # fmt: skip


def _entry_figures(rec: GuidanceRecord) -> dict[str, object]:
    """The entry frame's error and its prediction (mm): the error in ``path`` (x, y across the
    axis, z along it), its Mahalanobis distance², the predicted RMS and each source's RMS."""
    u = rec.uncertainty
    e = rec.served - rec.true
    return {
        "t_s": float(rec.t),
        "error_path_mm": [float(v * 1e3) for v in e],
        "mahalanobis2": float(u.mahalanobis2(e)),
        "predicted_rms_mm": float(u.rms * 1e3),
        "sources_rms_mm": {
            k: float(math.sqrt(max(float(np.trace(v)), 0.0)) * 1e3) for k, v in u.sources.items()
        },
    }


def _at(records: list[AxisRecord], t: float) -> AxisRecord:
    ts = np.array([r.t for r in records])
    return records[int(np.argmin(np.abs(ts - t)))]


def error_budget(
    records: dict[str, list[AxisRecord]],
    tip_ct: Array,
    times: Array,
    implant: Implant,
    dev: HoleDeviation,
    depth_margin: float,
) -> dict[str, float]:
    """Decompose the hole's deviation into its sources (mm, degrees).

    For the time the tip crossed the bone surface and the time it was deepest (from the TRUE
    ``tip_ct`` path at ``times``), the axis the controller used is compared with the same
    frames' axes computed with the true registration, the true hand-eye result, or both (the
    diagnostic chains of :class:`~robot.tracked_axis.TrackedAxis`), all in the TRUE ct frame:

    * ``registration`` = used − true-registration chain; ``handeye`` = used − true-hand-eye
      chain (the tool calibration ``T_tool_tip = T_flange_tool⁻¹ T_flange_tip`` of eq. 1);
    * ``tracking`` = the tracking-only chain (both true) − the plan: camera noise, filter lag,
      latency, patient motion;
    * ``control`` = the drilled hole − the axis used at those ticks (what the arm did not
      follow of its reference; at the apex against the depth stop, ``depth_margin`` [m] short
      of the used drill end — the margin itself is reported as ``depth_margin_mm``).

    Entry terms are lateral (⟂ the planned axis: the entry lies on the bone surface), apex terms
    3-D, angle terms between axes.  The terms add up (as vectors) to the hole's deviation up to
    their interaction.
    """
    rec = records
    if "used" not in rec or not rec["used"]:
        return {}
    imp = implant
    a = imp.axis
    depth = (tip_ct - imp.entry) @ a
    k_apex = int(np.argmax(depth))
    k_entry = int(np.argmax(depth >= 0.0))
    t_e, t_a = times[k_entry], times[k_apex]

    def lat(v: Array) -> float:
        return float(np.linalg.norm(v - (v @ a) * a) * 1e3)

    used_e, used_a = _at(rec["used"], t_e), _at(rec["used"], t_a)
    axis_used = used_a.apex - used_e.entry
    out: dict[str, float] = {}
    for name, label in (
        ("true_registration", "registration"),
        ("true_handeye", "handeye"),
    ):
        if name in rec:
            re_, ra = _at(rec[name], t_e), _at(rec[name], t_a)
            out[f"{label}_entry_mm"] = lat(used_e.entry - re_.entry)
            out[f"{label}_apex_mm"] = float(np.linalg.norm(used_a.apex - ra.apex) * 1e3)
            out[f"{label}_angle_deg"] = math.degrees(angle_between(axis_used, ra.apex - re_.entry))
    if "tracking_only" in rec:
        re_, ra = _at(rec["tracking_only"], t_e), _at(rec["tracking_only"], t_a)
        out["tracking_entry_mm"] = lat(re_.entry - imp.entry)
        out["tracking_apex_mm"] = float(np.linalg.norm(ra.apex - imp.drill_end) * 1e3)
        out["tracking_angle_deg"] = math.degrees(angle_between(ra.apex - re_.entry, a))
    # control: the hole against the axis the controller used at those times
    out["control_entry_mm"] = lat(dev.entry_point - used_e.entry)
    # the intended apex: the depth stop, ``depth_margin`` short of the used drill end
    u = axis_used / np.linalg.norm(axis_used)
    stop = used_a.apex - depth_margin * u
    out["control_apex_mm"] = float(np.linalg.norm(dev.apex_point - stop) * 1e3)
    out["depth_margin_mm"] = depth_margin * 1e3
    out["control_angle_deg"] = math.degrees(
        angle_between(dev.apex_point - dev.entry_point, axis_used)
    )
    return out


__all__ = [
    "BUDGET_CHAINS",
    "AxisRecord",
    "GuidanceRecord",
    "TruthRecorder",
    "display_figures",
    "error_budget",
]
