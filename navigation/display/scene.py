"""What one frame of the navigation display shows (paper III.B.2.c, IV: "hand-piece and
digitizer animation displayed in real time ... related to patient image information").

A :class:`DisplayState` holds the plan and the chosen implant, the CT volume (optional),
the tracked drill-tip pose ``T_ct_tip`` (tip frame: z along the drill axis, into bone) and
the digitizer-tip pose ``T_ct_dtip`` in CT coordinates [m], the guidance of this frame
(:class:`navigation.guidance.guide.Guidance`, optional: computed from ``T_ct_tip`` when absent),
the timestamp [s] and whether the poses are stale.  A stale pose is the *last known* pose:
the display draws it ghosted and says TRACKING LOST; it is never drawn as current.

Build one per frame, from the guidance of :class:`navigation.guidance.guide.Guide`::

    state = DisplayState.from_guidance(plan, guide.update(patient, tool, now),
                                       volume=ct, timestamp=now)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from navigation.guidance.guide import Figures, Guidance, GuidanceStatus, figures
from navigation.guidance.uncertainty import TipUncertainty
from planning import se3
from planning.ct import CTVolume
from planning.errors import InputError
from planning.plan import Implant, ImplantPlan
from planning.se3 import Array

MM = 1e-3
#: ``T_ct_tip`` must agree with ``T_ct_path · guidance.T_path_tip`` to this [m] / [rad].
CONSISTENCY_TOL = 1e-6

_REASONS = {
    GuidanceStatus.STALE: "stale poses",
    GuidanceStatus.DEGRADED: "degraded pose (monocular)",
    GuidanceStatus.MISSING_PATIENT: "patient marker not seen",
    GuidanceStatus.MISSING_TOOL: "handpiece not seen",
    GuidanceStatus.MISSING_BOTH: "no markers seen",
}


def _pose(T: object, name: str) -> Array | None:
    return None if T is None else se3.validate_transform(T, name)  # type: ignore[arg-type]


@dataclass(frozen=True)
class DisplayState:
    """One frame of the display.

    Attributes
    ----------
    plan: the implant plan (CT coordinates [m]).
    site: FDI code of the implant being drilled (``None``: the plan's first implant).
    volume: the CT, drawn as background (``None``: plan and instruments only).
    T_ct_tip: drill-tip pose in ct [m] (``None`` when never tracked).
    T_ct_dtip: digitizer-tip pose in ct [m] (``None`` when not in use).
    guidance: this frame's guidance; its status decides whether tracking is lost.
    timestamp: acquisition time [s].
    stale: the drill pose is the last known one, not current.
    digitizer_stale: likewise for the digitizer.
    drill_diameter: bit diameter [m] (``None``: the implant's diameter).
    label: free text shown with the timestamp (procedure step, mode).
    uncertainty: the tip's predicted uncertainty in ``path``
        (:class:`~navigation.guidance.uncertainty.TipUncertainty`; shown as ± on the
        numbers and an ellipse on the target view), or ``None``.
    """

    plan: ImplantPlan
    site: int | None = None
    volume: CTVolume | None = None
    T_ct_tip: Array | None = None
    T_ct_dtip: Array | None = None
    guidance: Guidance | None = None
    timestamp: float = 0.0
    stale: bool = False
    digitizer_stale: bool = False
    drill_diameter: float | None = None
    label: str = ""
    uncertainty: TipUncertainty | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.plan, ImplantPlan):
            raise InputError(
                field="plan", value=type(self.plan).__name__, expected="an ImplantPlan"
            )
        implant = self.plan.implant(self.site)  # PlanError naming "site" when unknown
        if self.volume is not None and not isinstance(self.volume, CTVolume):
            raise InputError(
                field="volume", value=type(self.volume).__name__, expected="a CTVolume or None"
            )
        object.__setattr__(self, "T_ct_tip", _pose(self.T_ct_tip, "T_ct_tip"))
        object.__setattr__(self, "T_ct_dtip", _pose(self.T_ct_dtip, "T_ct_dtip"))
        if not (isinstance(self.timestamp, (int, float)) and math.isfinite(self.timestamp)):
            raise InputError(field="timestamp", value=self.timestamp, expected="a finite time [s]")
        for name in ("stale", "digitizer_stale"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise InputError(field=name, value=getattr(self, name), expected="True or False")
        d = self.drill_diameter
        if d is not None and not (
            isinstance(d, (int, float)) and math.isfinite(d) and 0.5 * MM <= d <= 8 * MM
        ):
            raise InputError(field="drill_diameter", value=d, expected="0.5–8 mm in metres")
        if self.uncertainty is not None and not isinstance(self.uncertainty, TipUncertainty):
            raise InputError(
                field="uncertainty", value=type(self.uncertainty).__name__,
                expected="a TipUncertainty or None",
            )  # fmt: skip
        if not isinstance(self.label, str) or len(self.label) > 120:
            raise InputError(field="label", value=self.label, expected="text of ≤ 120 characters")
        g = self.guidance
        if g is not None:
            if not isinstance(g, Guidance):
                raise InputError(
                    field="guidance", value=type(g).__name__, expected="a Guidance or None"
                )
            if g.T_path_tip is not None and self.T_ct_tip is not None:
                T = implant.T_ct_path @ g.T_path_tip
                dt = float(np.linalg.norm(T[:3, 3] - self.T_ct_tip[:3, 3]))
                dr = se3.rotation_distance(T, self.T_ct_tip)
                if dt > CONSISTENCY_TOL or dr > CONSISTENCY_TOL:
                    raise InputError(
                        field="T_ct_tip",
                        value=f"{dt / MM:.3g} mm / {math.degrees(dr):.3g}° from the guidance pose",
                        expected=f"T_ct_path(site {implant.site}) · guidance.T_path_tip",
                    )

    @staticmethod
    def from_guidance(
        plan: ImplantPlan,
        guidance: Guidance,
        *,
        site: int | None = None,
        volume: CTVolume | None = None,
        T_ct_dtip: Array | None = None,
        timestamp: float = 0.0,
        digitizer_stale: bool = False,
        drill_diameter: float | None = None,
        label: str = "",
        uncertainty: TipUncertainty | None = None,
    ) -> DisplayState:
        """A state from one frame of :meth:`navigation.guidance.guide.Guide.update`: the tip pose
        is ``T_ct_path · T_path_tip`` and the pose counts as stale unless the status is ok."""
        if not isinstance(guidance, Guidance):
            raise InputError(field="guidance", value=type(guidance).__name__, expected="a Guidance")
        T_ct_tip = None
        if guidance.T_path_tip is not None:
            T_path_tip = se3.validate_transform(guidance.T_path_tip, "guidance.T_path_tip")
            T_ct_tip = plan.implant(site).T_ct_path @ T_path_tip
        return DisplayState(
            plan,
            site,
            volume,
            T_ct_tip,
            T_ct_dtip,
            guidance,
            timestamp,
            stale=not guidance.valid,
            digitizer_stale=digitizer_stale,
            drill_diameter=drill_diameter,
            label=label,
            uncertainty=uncertainty if guidance.T_path_tip is not None else None,
        )

    # --- derived ------------------------------------------------------------------------------

    @property
    def implant(self) -> Implant:
        return self.plan.implant(self.site)

    @property
    def bit_diameter(self) -> float:
        """Diameter [m] of the drawn bit."""
        return float(self.drill_diameter or self.implant.diameter)

    @property
    def T_path_tip(self) -> Array | None:
        """Tip pose in the planned path frame [m] (``None`` without a tip pose)."""
        if self.guidance is not None and self.guidance.T_path_tip is not None:
            return np.asarray(self.guidance.T_path_tip, dtype=np.float64)
        if self.T_ct_tip is None:
            return None
        return se3.invert(self.implant.T_ct_path) @ self.T_ct_tip

    @property
    def figures(self) -> Figures | None:
        """Guidance figures [m], [rad]: the guidance's own, else computed from ``T_ct_tip``."""
        if self.guidance is not None and self.guidance.figures is not None:
            return self.guidance.figures
        T = self.T_path_tip
        return None if T is None else figures(T, float(self.implant.drill_depth))

    @property
    def lost_reason(self) -> str | None:
        """Why the drill pose is not current (``None`` when it is)."""
        if self.guidance is not None and not self.guidance.valid:
            return _REASONS[self.guidance.status]
        if self.T_ct_tip is None:
            return "no handpiece pose"
        if self.stale:
            return "stale poses"
        return None

    @property
    def tracking_ok(self) -> bool:
        """True when the drill pose is current and may be drawn as such."""
        return self.lost_reason is None
