"""The simulated procedure against its ground truth, and its results as the freehand
session's calibration.

A real case has no ground truth; a simulated one does (:class:`~navigation.sim.world.SimWorld`
knows the true tips, the true patient-marker pose on the stent and the bead centres), so each
completed step of the case can be scored — that is what the tests and the demo's report
show next to the figures the system itself reports (RMS, FRE, predicted TRE):

* tip calibrations: ``tip_error_mm`` = ‖calibrated − true tip‖ (marker frame); the handpiece
  also ``axis_error_deg`` (calibrated vs true drill axis);
* digitized points: ``error_mm`` from the true bead centre in the patient-marker frame (it
  includes the digitizer's localisation error on the bead, by design);
* registration: the rotation error of ``T_ct_patient`` and the TRUE target registration
  error at the planned entry, apex and drilling end: ``‖T_est · T_true⁻¹ · p − p‖``.

:func:`freehand_calibration` turns a completed case into the
:class:`navigation.sim.freehand.Calibration` a freehand session drills with, so the session
uses the procedure's calibration rather than its own.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from navigation.calibration.registration import Registration
from navigation.procedure.calibration import pivot_from_dict
from navigation.procedure.runner import T_tool_tip_from_case
from navigation.sim.freehand import Calibration
from planning import se3
from planning.case import Case
from planning.errors import CaseError

MM = 1e-3


def _done(case: Case, step: str) -> bool:
    return case.state.state[step].value == "done"


def _tre(T_est: np.ndarray, T_true: np.ndarray, p_ct: np.ndarray) -> float:
    """True target registration error [m] at ``p_ct``."""
    return float(np.linalg.norm(se3.apply(T_est @ se3.invert(T_true), p_ct) - p_ct))


def truth_report(case: Case, world: Any) -> dict[str, dict[str, Any]]:
    """Every completed step of ``case`` scored against ``world``'s truth (mm, degrees)."""
    out: dict[str, dict[str, Any]] = {}
    for step, truth in (
        ("calibrate_digitizer_tip", world.T_digitizer_dtip),
        ("calibrate_handpiece_tip", world.T_tool_tip),
    ):
        if not _done(case, step):
            continue
        r = case.result(step)
        tip = np.asarray(r["tip_mm"], dtype=float) * MM
        out[step] = {"tip_error_mm": float(np.linalg.norm(tip - truth[:3, 3]) / MM)}
        if "axis" in r:
            out[step]["axis_error_deg"] = math.degrees(se3.angle_between(r["axis"], truth[:3, 2]))
    plan = world.phantom.plan
    T_patient_ct = se3.invert(world.T_ct_patient)
    for i, name in enumerate(plan.fiducial_names, 1):
        step = f"digitize_plm{i}"
        if step not in case.procedure.ids or not _done(case, step):
            continue
        p = np.asarray(case.result(step)["point_mm"], dtype=float) * MM
        true = se3.apply(T_patient_ct, world.fiducial_truth(name))
        out[step] = {"error_mm": float(np.linalg.norm(p - true) / MM)}
    if _done(case, "registration"):
        T = case.T_ct_patient()
        imp = plan.implant()
        out["registration"] = {
            "rotation_error_deg": math.degrees(se3.rotation_distance(T, world.T_ct_patient)),
            "tre_entry_mm": _tre(T, world.T_ct_patient, imp.entry) / MM,
            "tre_apex_mm": _tre(T, world.T_ct_patient, imp.apex) / MM,
            "tre_drill_end_mm": _tre(T, world.T_ct_patient, imp.drill_end) / MM,
        }
    return out


def freehand_calibration(case: Case, world: Any) -> Calibration:
    """The calibration of a completed case as :class:`navigation.sim.freehand.Calibration`
    (its error figures from ``world``'s truth)."""
    if case.next_step is not None:
        raise CaseError(
            field="case", value=f"next step {case.next_step.id}", expected="a completed procedure"
        )
    plan = case.plan
    reg = Registration.fit(plan.fiducial_points(), case.digitized_points(), plan.fiducial_names)
    T_tool_tip = T_tool_tip_from_case(case)
    frames = sum(int(r.get("frames_rendered", 0)) for r in case.state.results.values())
    return Calibration(
        T_tool_tip=T_tool_tip,
        T_ct_patient=case.T_ct_patient(),
        tool_pivot=pivot_from_dict(case.result("calibrate_handpiece_tip")),
        digitizer_pivot=pivot_from_dict(case.result("calibrate_digitizer_tip")),
        registration=reg,
        tip_error=float(np.linalg.norm(T_tool_tip[:3, 3] - world.T_tool_tip[:3, 3])),
        axis_error=se3.angle_between(T_tool_tip[:3, 2], world.T_tool_tip[:3, 2]),
        target_error=_tre(case.T_ct_patient(), world.T_ct_patient, world.implant.entry),
        frames=frames,
    )


__all__ = ["freehand_calibration", "truth_report"]
