"""A completed case as the navigation uses it: the handpiece tip frame and the transform chain
of paper eq. 1.

The procedure itself is run by :class:`navigation.procedure.session.ProcedureSession` from
operator events and tracking results; these helpers read what it saved.
"""

from __future__ import annotations

import numpy as np

from navigation.guidance.chain import TransformChain
from planning import se3
from planning.case import Case
from planning.errors import CaseError
from planning.se3 import Array

MM = 1e-3


def T_tool_tip_from_case(case: Case) -> Array:
    """The handpiece tip frame in its marker frame [m] (z along the drill) from step 7.

    Args:
        case: a case whose handpiece tip calibration is done.

    Returns:
        ``T_tool_tip`` (4, 4): with the sleeve-spin axis when the step has it
        (``T_marker_tip_mm``), else the tip position with the marker's axes.
    """
    r = case.result("calibrate_handpiece_tip")
    if "T_marker_tip_mm" in r:
        return se3.from_mm(np.asarray(r["T_marker_tip_mm"], dtype=float))
    return se3.make_transform(None, np.asarray(r["tip_mm"], dtype=float) * MM)


def chain_from_case(case: Case, site: int | None = None) -> TransformChain:
    """Paper eq. 1 from a completed case: plan path, registration and handpiece tip.

    Args:
        case: a case with a plan, its registration and handpiece calibration done.
        site: the implant site (default: the plan's first implant).

    Raises:
        CaseError: the case has no plan, or a step it needs is not done.
    """
    if case.plan is None:
        raise CaseError(field="case plan", value="none", expected="a case with a plan")
    return TransformChain(
        case.plan.T_ct_path(site), case.T_ct_patient(), T_tool_tip_from_case(case)
    )


__all__ = ["T_tool_tip_from_case", "chain_from_case"]
