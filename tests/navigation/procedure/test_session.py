"""The procedure driven by operator events and synthetic poses with known answers (no
rendering, no simulator): every step's result is checked against the geometry it was made
from, and every refusal and error is named."""

from __future__ import annotations

import math

import numpy as np
import pytest

from navigation.markers.geometry import default_marker
from navigation.markers.pose import MarkerPose
from navigation.procedure import events as ev
from navigation.procedure.config import ProcedureConfig
from navigation.procedure.runner import T_tool_tip_from_case, chain_from_case
from navigation.procedure.session import ProcedureSession, plm_index
from navigation.tracking.pose_source import PoseFrame
from planning import se3
from planning.case import Case
from planning.errors import (
    CalibrationError,
    CaseError,
    DigitizationError,
    InputError,
    ProcedureOrderError,
    RegistrationError,
    TrackingError,
)
from planning.patient import PatientInfo
from planning.phantom import make_phantom
from tests.pivot_poses import pivot_poses

NAMES = {"patient": "L", "digitizer": "Seven", "tool": "T"}
MARKERS = {role: default_marker(name) for role, name in NAMES.items()}
CFG = ProcedureConfig.quick(recognise_max_frames=8, digitize_max_frames=30)
B_DTIP = np.array([0.004, -0.02, 0.1])  # digitizer tip in its marker frame [m]
B_TIP = np.array([0.0, -0.03, 0.075])  # handpiece tip [m]
U_DRILL = np.array([0.0, 0.6, 0.8])  # drill axis in the handpiece marker frame
DIVOT = np.array([0.05, 0.03, 0.5])  # cam [m]
T_CAM_PATIENT = se3.make_transform(se3.from_rotvec([0.1, 2.9, 0.2])[:3, :3], [-0.03, 0.07, 0.55])
T_CT_PATIENT = se3.make_transform(se3.from_rotvec([0.3, -0.2, 0.1])[:3, :3], [0.01, 0.02, -0.03])


@pytest.fixture(scope="module")
def plan():
    return make_phantom().plan


def _frame(t: float, **poses: np.ndarray | None) -> PoseFrame:
    out = {}
    for role, T in poses.items():
        name = NAMES[role]
        out[name] = MarkerPose.missing(name, t) if T is None else MarkerPose.from_matrix(name, T, t)
    return PoseFrame(t, out)


def _pivot_poses(b: np.ndarray, spread: float, n: int = 40, axis: np.ndarray | None = None):
    return pivot_poses(DIVOT, b, spread, n, axis)


def _digitizer_on(p_patient: np.ndarray) -> np.ndarray:
    """A digitizer pose whose tip is at ``p_patient`` (patient-marker frame)."""
    R = se3.from_rotvec([2.8, 0.1, 0.0])[:3, :3]
    return se3.make_transform(R, se3.apply(T_CAM_PATIENT, p_patient) - R @ B_DTIP)


def _feed(session: ProcedureSession, frames) -> ev.Progress:
    p = ev.Progress()
    for f in frames:
        p = session.track(f)
        if p.done is not None:
            break
    return p


def _recognise(session: ProcedureSession, role: ev.Role) -> ev.Progress:
    session.handle(ev.RecogniseMarker(role))
    T = se3.make_transform(None, [0.0, 0.0, 0.5])
    frames = [_frame(0.0, **{role.value: None})] + [
        _frame(0.1 * k, **{role.value: T}) for k in (1, 2, 3)
    ]
    return _feed(session, frames)


def _through_calibration(session: ProcedureSession) -> None:
    session.handle(ev.InstallPatientMarker())
    session.handle(ev.EnterPatient(PatientInfo("X-1")))
    for role in ev.Role:
        _recognise(session, role)
    for role, b in ((ev.Role.DIGITIZER, B_DTIP), (ev.Role.TOOL, B_TIP)):
        session.handle(ev.StartPivot(role, math.radians(30.0)))
        _feed(session, [_frame(0.0, **{role.value: T}) for T in _pivot_poses(b, math.radians(30))])
        p = session.handle(ev.FinishPivot())
    session.handle(ev.StartSpin())
    _feed(session, [_frame(0.0, tool=T) for T in _pivot_poses(B_TIP, 0.6, axis=U_DRILL)])
    p = session.handle(ev.FinishSpin())
    assert p.done.id == "calibrate_handpiece_tip"


def _digitize(session: ProcedureSession, i: int, p_patient: np.ndarray, approach: int = 0):
    idle = [_frame(0.0, patient=T_CAM_PATIENT, digitizer=None)] * approach
    assert _feed(session, idle).done is None
    session.handle(ev.CapturePLM(f"PLM{i}"))
    T = _digitizer_on(p_patient)
    return _feed(session, [_frame(0.01 * k, patient=T_CAM_PATIENT, digitizer=T) for k in range(30)])


def _truth(plan, name: str) -> np.ndarray:
    return se3.apply(se3.invert(T_CT_PATIENT), plan.fiducials[name])


def test_whole_procedure_from_events_gives_the_known_answers(tmp_path, plan) -> None:
    case = Case.create(tmp_path / "c", plan=plan)
    session = ProcedureSession(case, MARKERS, CFG)
    p = session.handle(ev.InstallPatientMarker("stent clamp"))
    assert p.done.id == "install_patient_marker"
    assert p.result == {"marker": "L", "mount": "stent clamp", "n_leds": 5, "t_end_s": 0.0,
                        "frames_rendered": 0, "wall_s": p.result["wall_s"]}  # fmt: skip
    assert session.handle(ev.EnterPatient(PatientInfo("X-1"))).done.id == "patient_information"
    assert case.patient.patient_id == "X-1"
    p = _recognise(session, ev.Role.PATIENT)
    r = p.result
    assert (r["frames"], r["first_ok_frame"], r["consecutive_ok"]) == (4, 1, 3)
    assert r["statuses"] == {"missing": 1, "ok": 3} and r["position_mm"] == [0.0, 0.0, 500.0]
    assert r["t_end_s"] == 0.3 and r["frames_rendered"] == 4
    assert p.waiting == "step 4 recognise_digitizer_marker"
    _recognise(session, ev.Role.DIGITIZER)
    _recognise(session, ev.Role.TOOL)
    # step 6: a pivot too narrow is refused, the wider one calibrates the known tip
    session.handle(ev.StartPivot(ev.Role.DIGITIZER, math.radians(5.0)))
    _feed(session, [_frame(0.0, digitizer=T) for T in _pivot_poses(B_DTIP, math.radians(5))])
    p = session.handle(ev.FinishPivot())
    assert p.done is None and "rotation spread" in p.refused
    assert p.waiting == "StartPivot (pivot again, wider)"
    session.handle(ev.StartPivot(ev.Role.DIGITIZER, math.radians(30.0)))
    _feed(session, [_frame(0.0, digitizer=T) for T in _pivot_poses(B_DTIP, math.radians(30))])
    p = session.handle(ev.FinishPivot())
    r = p.result
    assert np.allclose(r["tip_mm"], B_DTIP * 1e3, atol=1e-6) and r["rms_mm"] < 1e-6
    assert [a["outcome"] for a in r["attempts"]] == ["refused", "good"]
    assert [a["spread_target_deg"] for a in r["attempts"]] == [5.0, 30.0]
    assert r["attempts"][1]["statuses"] == {"ok": 40} and r["frames_rendered"] == 80
    # step 7: pivot, then the sleeve spin gives the drill axis
    session.handle(ev.StartPivot(ev.Role.TOOL))
    _feed(session, [_frame(0.0, tool=T) for T in _pivot_poses(B_TIP, math.radians(30))])
    p = session.handle(ev.FinishPivot())
    assert p.done is None and p.refused is None and p.waiting.startswith("StartSpin")
    session.handle(ev.StartSpin())
    _feed(session, [_frame(0.0, tool=T) for T in _pivot_poses(B_TIP, 0.6, axis=U_DRILL)])
    r = session.handle(ev.FinishSpin()).result
    assert (
        np.allclose(r["axis"], U_DRILL, atol=1e-9) and r["attempts"][0]["spread_target_deg"] is None
    )
    T_tip = T_tool_tip_from_case(case)
    assert np.allclose(T_tip[:3, 3], B_TIP, atol=1e-9) and np.allclose(T_tip[:3, 2], U_DRILL)
    # steps 8–10: the digitized points are the beads in the patient-marker frame
    for i, name in enumerate(plan.fiducial_names, 1):
        r = _digitize(session, i, _truth(plan, name), approach=2).result
        assert np.allclose(r["point_mm"], _truth(plan, name) * 1e3, atol=1e-6)
        assert (r["fiducial"], r["n_frames"], r["frames"]) == (name, 24, 26)
        assert r["jitter_rms_mm"] < 1e-6 and r["refused_windows"] == 0
    p = session.handle(ev.AcceptRegistration())
    assert p.done.id == "registration" and p.result["fre_mm"] < 1e-6
    # a perfect fit does not make the prediction perfect: the FLE is the model's (seating
    # and CT localisation; no jitter here), not the FRE's
    cfg = session.config
    fle_model = np.sqrt(3 * cfg.seating_spec**2 + cfg.ct_fle**2) * 1e3
    assert p.result["fle_estimated_mm"] < 1e-6
    assert p.result["fle_model_mm"] == pytest.approx(fle_model, rel=1e-6)
    assert p.result["fle_used_mm"] == pytest.approx(fle_model, rel=1e-6)
    assert p.result["tre_entry_mm"] > 0.5 * fle_model / np.sqrt(3)
    # the shared terms: a perfect pivot leaves no tip term; the patient frame's stated bias at
    # the entry's lever from the marker, and the stent's stated reseat about the beads
    shared = p.result["tre_shared"]
    assert shared["digitizer_tip"]["entry_mm"] < 1e-6
    imp = plan.implant()
    r = se3.apply(se3.invert(T_CT_PATIENT), imp.entry) - MARKERS["patient"].leds.mean(axis=0)
    s_r, s_t = cfg.patient_rotation_spec, cfg.patient_translation_spec
    expect = np.sqrt(3 * s_t**2 + 2 * s_r**2 * (r @ r)) * 1e3  # σ_θ² tr([r]×[r]×ᵀ) = 2σ_θ²|r|²
    assert shared["patient_marker"]["entry_mm"] == pytest.approx(expect, rel=1e-6)
    arm = imp.entry - plan.fiducial_points().mean(axis=0)
    expect = np.sqrt(
        cfg.stent_reseat_spec**2 + 2 * cfg.stent_reseat_angle_spec**2 / 3 * (arm @ arm)
    )
    assert shared["stent_reseat"]["entry_mm"] == pytest.approx(expect * 1e3, rel=1e-6)
    total = p.result["tre_entry_fle_mm"] ** 2 + sum(v["entry_mm"] ** 2 for v in shared.values())
    assert p.result["tre_entry_mm"] == pytest.approx(np.sqrt(total), rel=1e-9)
    assert p.result["tre_entry_mm"] < p.result["tre_entry_95_mm"] < 2 * p.result["tre_entry_mm"]
    assert p.result["redigitized"] == [] and p.waiting == "nothing (the procedure is complete)"
    assert np.allclose(case.T_ct_patient(), T_CT_PATIENT, atol=1e-9)
    assert case.next_step is None and chain_from_case(case) is not None


def test_a_bad_fiducial_is_redone_then_accepted(tmp_path, plan) -> None:
    case = Case.create(tmp_path / "c", plan=plan)
    session = ProcedureSession(case, MARKERS, CFG)
    _through_calibration(session)
    off = np.array([0.004, 0.0, 0.0])
    for i, name in enumerate(plan.fiducial_names, 1):
        _digitize(session, i, _truth(plan, name) + (off if i == 2 else 0.0))
    p = session.handle(ev.AcceptRegistration())
    assert p.done is None and p.redo == "digitize_plm2" and "FRE" in p.refused
    assert _digitize(session, 2, _truth(plan, "PLM2")).done.id == "digitize_plm2"
    p = session.handle(ev.AcceptRegistration())
    assert p.result["redigitized"] == ["PLM2"] and p.result["fre_mm"] < 1e-6
    # a second refusal after a redo is an error
    case2 = Case.create(tmp_path / "d", plan=plan)
    s2 = ProcedureSession(case2, MARKERS, CFG)
    _through_calibration(s2)
    for i, name in enumerate(plan.fiducial_names, 1):
        _digitize(s2, i, _truth(plan, name) + (off if i == 2 else 0.0))
    assert s2.handle(ev.AcceptRegistration()).redo == "digitize_plm2"
    _digitize(s2, 2, _truth(plan, "PLM2") - off)
    with pytest.raises(RegistrationError, match="FRE"):
        s2.handle(ev.AcceptRegistration())


def test_failures_are_named_and_leave_the_step_pending(tmp_path, plan) -> None:
    case = Case.create(tmp_path / "c", plan=plan)
    session = ProcedureSession(case, MARKERS, CFG)
    with pytest.raises(ProcedureOrderError, match=r"step 3 recognise_patient_marker: got needs 1"):
        session.handle(ev.RecogniseMarker(ev.Role.PATIENT))
    session.handle(ev.InstallPatientMarker())
    session.handle(ev.EnterPatient(PatientInfo("X-1")))
    session.handle(ev.RecogniseMarker(ev.Role.PATIENT))
    with pytest.raises(TrackingError, match=r"marker 'L' \(patient\) recognition: got not ok"):
        _feed(session, [_frame(0.0, patient=None)] * 8)
    assert case.next_step.id == "recognise_patient_marker"
    for role in ev.Role:
        _recognise(session, role)
    session.handle(ev.StartPivot(ev.Role.DIGITIZER))
    with pytest.raises(ProcedureOrderError, match=r"event CapturePLM: got during calibrate_digi"):
        session.handle(ev.CapturePLM("PLM1"))
    with pytest.raises(ProcedureOrderError, match="event StartSpin: got no handpiece tip"):
        session.handle(ev.StartSpin())
    assert session.handle(ev.Cancel()).waiting == "step 6 calibrate_digitizer_tip"
    session.handle(ev.StartPivot(ev.Role.DIGITIZER))
    narrow = [_frame(0.0, digitizer=T) for T in _pivot_poses(B_DTIP, math.radians(5))]
    assert "pivot" in session.handle(ev.FinishPivot()).refused  # no poses at all: refused
    session.handle(ev.StartPivot(ev.Role.DIGITIZER))
    _feed(session, narrow)
    assert "rotation spread" in session.handle(ev.FinishPivot()).refused
    session.handle(ev.StartPivot(ev.Role.DIGITIZER))
    _feed(session, narrow)
    with pytest.raises(CalibrationError, match="Seven tip calibration: got 3 attempts refused"):
        session.handle(ev.FinishPivot())
    assert case.next_step.id == "calibrate_digitizer_tip"


def test_event_checks(tmp_path, plan) -> None:
    with pytest.raises(CaseError, match="case plan: got none"):
        ProcedureSession(Case.create(tmp_path / "a"), MARKERS)
    case = Case.create(tmp_path / "b", plan=plan)
    with pytest.raises(InputError, match=r"markers: got \['patient'\], expected roles"):
        ProcedureSession(case, {"patient": MARKERS["patient"]})
    session = ProcedureSession(case, MARKERS, CFG)
    with pytest.raises(InputError, match="event: got str"):
        session.handle("capture-plm")  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"StartPivot\.role: got patient"):
        session.handle(ev.StartPivot(ev.Role.PATIENT))
    with pytest.raises(ProcedureOrderError, match="event FinishPivot: got no pivot in progress"):
        session.handle(ev.FinishPivot())
    with pytest.raises(ProcedureOrderError, match="event FinishSpin: got no spin in progress"):
        session.handle(ev.FinishSpin())
    with pytest.raises(InputError, match="fiducial: got PLM9, expected one of PLM1, PLM2, PLM3"):
        plm_index(case, "PLM9")
    assert plm_index(case, "PLM2") == 2 and plm_index(case, "plm3") == 3
    with pytest.raises(ValueError, match="'nobody' is not a valid Role"):
        session.handle(ev.RecogniseMarker("nobody"))  # type: ignore[arg-type]


def test_digitizer_that_never_rests_is_refused(tmp_path, plan) -> None:
    case = Case.create(tmp_path / "c", plan=plan)
    session = ProcedureSession(case, MARKERS, CFG)
    _through_calibration(session)
    session.handle(ev.CapturePLM("PLM1"))
    moving = [
        _frame(0.01 * k, patient=T_CAM_PATIENT, digitizer=_digitizer_on([0.02 * (k % 2), 0, 0]))
        for k in range(30)
    ]
    with pytest.raises(DigitizationError, match="PLM1: got no still window in 30 frames"):
        _feed(session, moving)
    assert case.next_step.id == "digitize_plm1" and session.activity is None
