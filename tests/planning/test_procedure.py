import random

import numpy as np
import pytest

from planning.errors import InputError, ProcedureOrderError, TransformError
from planning.procedure import RECORD, Procedure, ProcedureState, StepState, validate_result


def result_for(step):
    """A structurally valid result for ``step``."""
    if step.startswith("recognise_"):
        return {"marker": "T"}
    if step.startswith("calibrate_"):
        return {"tip_mm": [1.0, 2.0, 150.0], "rms_mm": 0.12}
    if step.startswith("digitize_plm"):
        return {"point_mm": [10.0, -5.0, 30.0]}
    if step == "registration":
        return {"T_ct_patient_mm": np.eye(4).tolist(), "fre_mm": 0.3}
    if step == "patient_information":
        return {"patient_id": "P1"}
    return {}


def run_all(state):
    for s in state.procedure.steps:
        state.apply(s.id, result_for(s.id))


def test_steps_follow_the_paper():
    p = Procedure()
    assert [s.number for s in p.steps] == list(range(1, 12))
    assert p.ids[:3] == (
        "install_patient_marker",
        "patient_information",
        "recognise_patient_marker",
    )
    assert p.ids[7:10] == ("digitize_plm1", "digitize_plm2", "digitize_plm3")
    assert p.ids[-1] == "registration"
    p4 = Procedure(4)
    assert p4.ids[-2:] == ("digitize_plm4", "registration") and p4.steps[-1].number == 12


def test_out_of_order_steps_refused():
    st = ProcedureState(Procedure())
    with pytest.raises(
        ProcedureOrderError,
        match=r"step 8 digitize_plm1: got needs "
        r"3 recognise_patient_marker \(pending\), 6 calibrate_digitizer_tip "
        r"\(pending\)",
    ):
        st.apply("digitize_plm1", result_for("digitize_plm1"))
    with pytest.raises(
        ProcedureOrderError,
        match=r"step 3 recognise_patient_marker: got needs "
        r"1 install_patient_marker \(pending\), 2 patient_information",
    ):
        st.check_can_run("recognise_patient_marker")
    with pytest.raises(
        ProcedureOrderError,
        match=r"tracking/drilling record: got needs "
        r"11 registration \(pending\), 7 calibrate_handpiece_tip",
    ):
        st.check_can_record()
    assert all(v is StepState.PENDING for v in st.state.values())  # nothing changed


def test_full_run_and_next_step():
    st = ProcedureState(Procedure())
    assert st.next_step.id == "install_patient_marker"
    st.apply("patient_information", result_for("patient_information"))
    assert st.next_step.id == "install_patient_marker"
    run_all(st)
    assert st.complete and st.next_step is None
    st.check_can_record()


def test_digitizer_recalibration_invalidates_points_and_registration():
    st = ProcedureState(Procedure())
    run_all(st)
    inv = st.apply("calibrate_digitizer_tip", result_for("calibrate_digitizer_tip"))
    assert inv == ("digitize_plm1", "digitize_plm2", "digitize_plm3", "registration")
    assert st.next_step.id == "digitize_plm1"
    assert st.revision["calibrate_digitizer_tip"] == 2
    with pytest.raises(ProcedureOrderError, match=r"needs 8 digitize_plm1 \(invalidated\)"):
        st.check_can_run("registration")
    with pytest.raises(ProcedureOrderError, match=r"11 registration \(invalidated\)"):
        st.check_can_record()


def test_handpiece_recalibration_and_patient_edit_invalidate_nothing():
    st = ProcedureState(Procedure())
    run_all(st)
    assert st.apply("calibrate_handpiece_tip", result_for("calibrate_handpiece_tip")) == ()
    assert st.apply("patient_information", {"patient_id": "P2"}) == ()
    assert st.complete


def test_patient_marker_reinstalled_invalidates_its_chain():
    st = ProcedureState(Procedure())
    run_all(st)
    inv = st.apply("install_patient_marker", {})
    assert inv == (
        "recognise_patient_marker",
        "digitize_plm1",
        "digitize_plm2",
        "digitize_plm3",
        "registration",
    )
    assert st.next_step.id == "recognise_patient_marker"


def test_random_operations_keep_the_invariant():
    """Whatever is redone, every DONE step's used steps are DONE and unchanged since."""
    rng = random.Random(5)
    proc = Procedure(4)
    st = ProcedureState(proc)
    used_rev = {}
    for _ in range(400):
        s = rng.choice(proc.steps)
        try:
            st.apply(s.id, result_for(s.id))
        except ProcedureOrderError:
            continue
        used_rev[s.id] = {u: st.revision[u] for u in s.uses}
        for step in proc.steps:
            if st.state[step.id] is StepState.DONE:
                for u in step.uses:
                    assert st.state[u] is StepState.DONE
                    assert st.revision[u] == used_rev[step.id][u]


def test_result_validation():
    for step in Procedure().ids:
        if step != "patient_information":
            assert validate_result(step, result_for(step)) == result_for(step)
    with pytest.raises(InputError, match=r"result\.marker: got None, expected the marker name"):
        validate_result("recognise_handpiece_marker", {})
    with pytest.raises(InputError, match=r"result\.tip_mm: got \[1, 2\], expected a list of 3"):
        validate_result("calibrate_handpiece_tip", {"tip_mm": [1, 2], "rms_mm": 0.1})
    with pytest.raises(
        InputError, match=r"result\.rms_mm: got -0\.1, expected a finite number ≥ 0"
    ):
        validate_result("calibrate_digitizer_tip", {"tip_mm": [1, 2, 3], "rms_mm": -0.1})
    with pytest.raises(InputError, match=r"result: got not plain JSON"):
        validate_result("digitize_plm1", {"point_mm": [1, 2, float("nan")]})
    with pytest.raises(InputError, match=r"result: got ndarray, expected a JSON object"):
        validate_result("digitize_plm1", np.zeros(3))
    bad = np.eye(4)
    bad[0, 0] = 2
    with pytest.raises(TransformError, match=r"T_ct_patient_mm: got max\|RᵀR−I\|"):
        validate_result("registration", {"T_ct_patient_mm": bad.tolist(), "fre_mm": 0.1})
    with pytest.raises(InputError, match=r"T_ct_patient_mm: got \[1, 2\], expected a 4×4"):
        validate_result("registration", {"T_ct_patient_mm": [1, 2], "fre_mm": 0.1})
    with pytest.raises(InputError, match=r"result\.kind: got surgery, expected 'tracking' or"):
        validate_result(RECORD, {"kind": "surgery"})


def test_bad_procedure_arguments():
    with pytest.raises(InputError, match=r"n_fiducials: got 2, expected an integer 3–12"):
        Procedure(2)
    with pytest.raises(InputError, match=r"step: got drill, expected one of install_patient"):
        Procedure().spec("drill")
