"""The chain of eq. 1 from a case: the handpiece tip frame with or without its drill axis."""

from __future__ import annotations

import numpy as np
import pytest

from navigation.procedure.runner import T_tool_tip_from_case, chain_from_case
from planning import se3
from planning.case import Case
from planning.errors import CaseError


def test_tip_frame_without_a_spin_keeps_the_marker_axes(tmp_path) -> None:
    case = Case.create(tmp_path / "c", n_fiducials=3)
    case.complete("install_patient_marker", {"marker": "L"})
    case.complete("patient_information", {"patient_id": "X"})
    case.complete("recognise_handpiece_marker", {"marker": "T"})
    case.complete("calibrate_handpiece_tip", {"tip_mm": [1.0, -30.0, 75.0], "rms_mm": 0.2})
    T = T_tool_tip_from_case(case)
    assert np.allclose(T, se3.make_transform(None, [0.001, -0.03, 0.075]))
    with pytest.raises(CaseError, match="case plan: got none, expected a case with a plan"):
        chain_from_case(case)


def test_tip_frame_with_the_spin_axis(tmp_path) -> None:
    case = Case.create(tmp_path / "c", n_fiducials=3)
    case.complete("install_patient_marker", {"marker": "L"})
    case.complete("patient_information", {"patient_id": "X"})
    case.complete("recognise_handpiece_marker", {"marker": "T"})
    T_marker_tip = se3.frame_from_z([0.0, 0.6, 0.8], [0.0, -0.03, 0.075])
    case.complete(
        "calibrate_handpiece_tip",
        {
            "tip_mm": [0.0, -30.0, 75.0],
            "rms_mm": 0.2,
            "T_marker_tip_mm": se3.to_mm(T_marker_tip).tolist(),
        },
    )
    T = T_tool_tip_from_case(case)
    assert np.allclose(T, T_marker_tip, atol=1e-12) and np.allclose(T[:3, 2], [0.0, 0.6, 0.8])
    with pytest.raises(CaseError, match="step 11 registration: got pending"):
        case.T_ct_patient()
