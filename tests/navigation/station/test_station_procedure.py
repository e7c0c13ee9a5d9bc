"""The station's procedure: page events and synthetic frames with known answers in, page
messages out — the live figures (poses, pivot RMS, jitter) agree with what the session saves
to the case, and every bad or refused event gets a named error, never a traceback."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from navigation.markers.geometry import default_marker
from navigation.markers.pose import MarkerPose
from navigation.procedure.config import ProcedureConfig
from navigation.station.procedure import LIVE_MIN_POSES, StationProcedure, summary
from navigation.tracking.pose_source import PoseFrame
from planning import se3
from planning.case import Case
from planning.phantom import make_phantom
from tests.pivot_poses import pivot_poses

NAMES = {"patient": "L", "digitizer": "Seven", "tool": "T"}
MARKERS = {role: default_marker(name) for role, name in NAMES.items()}
CFG = ProcedureConfig.quick(recognise_max_frames=8, digitize_max_frames=60)
B_DTIP = np.array([0.004, -0.02, 0.1])  # digitizer tip in its marker frame [m]
B_TIP = np.array([0.0, -0.03, 0.075])
U_DRILL = np.array([0.0, 0.6, 0.8])
DIVOT = np.array([0.05, 0.03, 0.5])
T_CAM_PATIENT = se3.make_transform(se3.from_rotvec([0.1, 2.9, 0.2])[:3, :3], [-0.03, 0.07, 0.55])
T_CT_PATIENT = se3.make_transform(se3.from_rotvec([0.3, -0.2, 0.1])[:3, :3], [0.01, 0.02, -0.03])


def _frame(t: float, **poses) -> PoseFrame:
    out = {}
    for role, T in poses.items():
        name = NAMES[role]
        out[name] = MarkerPose.missing(name, t) if T is None else MarkerPose.from_matrix(name, T, t)
    return PoseFrame(t, out)


def _pivot(b, spread: float, n: int = 40, axis=None):
    return pivot_poses(DIVOT, b, spread, n, axis)


@pytest.fixture
def proc(tmp_path):
    case = Case.create(tmp_path / "case", plan=make_phantom().plan)
    return StationProcedure(case, MARKERS, CFG, every=4)


def _send(proc: StationProcedure, **msg):
    return proc.on_text(json.dumps(msg))


def _ok(proc: StationProcedure, **msg) -> dict:
    out, reply = _send(proc, **msg)
    assert reply is None, reply
    assert out["type"] == "procedure"
    return out


def _feed(proc: StationProcedure, frames) -> list[dict]:
    out = []
    for f in frames:
        out += proc.track(f)
    return out


def _through_recognition(proc: StationProcedure) -> None:
    _ok(proc, type="InstallPatientMarker")
    m = _ok(proc, type="EnterPatient", patient={"patient_id": "PID-4711", "name": "Jane Roe"})
    assert m["results"]["patient_information"] == {"entered": True}
    assert "PID-4711" not in json.dumps(m) and "Jane Roe" not in json.dumps(m)
    T = se3.make_transform(None, [0.0, 0.0, 0.5])
    for role in ("patient", "digitizer", "tool"):
        m = _ok(proc, type="RecogniseMarker", role=role)
        assert m["live"] == {"kind": "recognition", "marker": NAMES[role], "frames": 0,
                             "ok_in_a_row": 0, "need": 3}  # fmt: skip
        msgs = _feed(proc, [_frame(0.1 * k, **{role: T}) for k in range(3)])
        assert msgs[-1]["done"] == f"recognise_{'handpiece' if role == 'tool' else role}_marker"


def test_the_walk_gives_page_figures_equal_to_the_saved_case(proc) -> None:
    _through_recognition(proc)
    # pivot of the digitizer: live poses and the fit of the poses so far
    m = _ok(proc, type="StartPivot", role="digitizer", target_spread_deg=30)
    assert m["active"] == "calibrate_digitizer_tip" and m["live"]["kind"] == "pivot"
    poses = _pivot(B_DTIP, math.radians(30.0))
    msgs = _feed(proc, [_frame(0.0, digitizer=T) for T in poses])
    assert len(msgs) == len(poses) // 4  # one every 4 frames of the activity
    live = msgs[-1]["live"]
    assert live["poses"] == len(poses) and live["attempt"] == 1
    assert live["rms_mm"] < 1e-3 and 25.0 < live["spread_deg"] < 35.0  # exact poses
    early = msgs[0]["live"]
    assert early["poses"] == 4 < LIVE_MIN_POSES and early["rms_mm"] is None
    m = _ok(proc, type="FinishPivot")
    saved = proc.case.result("calibrate_digitizer_tip")
    assert m["done"] == "calibrate_digitizer_tip" and m["live"] is None
    assert m["results"]["calibrate_digitizer_tip"]["rms_mm"] == round(saved["rms_mm"], 4)
    assert np.allclose(m["results"]["calibrate_digitizer_tip"]["tip_mm"], B_DTIP * 1e3, atol=1e-3)
    # the handpiece: pivot, then the sleeve spin
    _ok(proc, type="StartPivot", role="tool")
    _feed(proc, [_frame(0.0, tool=T) for T in _pivot(B_TIP, math.radians(30.0))])
    m = _ok(proc, type="FinishPivot")
    assert m["done"] is None and m["live"]["kind"] == "spin_wait"
    _ok(proc, type="StartSpin")
    msgs = _feed(proc, [_frame(0.0, tool=T) for T in _pivot(B_TIP, 0.6, axis=U_DRILL)])
    assert msgs[-1]["live"]["kind"] == "spin" and msgs[-1]["live"]["poses"] == 40
    assert _ok(proc, type="FinishSpin")["done"] == "calibrate_handpiece_tip"
    # PLM1..3: the live jitter of the completing frame is the saved jitter
    plan = proc.case.plan
    rng = np.random.default_rng(3)
    for i, name in enumerate(plan.fiducial_names, start=1):
        p = se3.apply(se3.invert(T_CT_PATIENT), plan.fiducials[name])
        R = se3.from_rotvec([2.8, 0.1, 0.0])[:3, :3]
        base = se3.apply(T_CAM_PATIENT, p) - R @ B_DTIP
        m = _ok(proc, type="CapturePLM", name=name)
        assert m["live"]["kind"] == "digitization" and m["live"]["jitter_mm"] is None
        frames = [_frame(0.01 * k, patient=T_CAM_PATIENT,
                         digitizer=se3.make_transform(R, base + rng.normal(0, 2e-4, 3)))
                  for k in range(CFG.digitize_window)]  # fmt: skip
        msgs = _feed(proc, frames)
        done = msgs[-1]
        saved = proc.case.result(f"digitize_plm{i}")
        assert done["done"] == f"digitize_plm{i}"
        assert done["live"]["window_frames"] == CFG.digitize_window
        assert done["live"]["jitter_mm"] == pytest.approx(saved["jitter_rms_mm"], abs=1e-4)
        assert 0.1 < saved["jitter_rms_mm"] < 0.6  # 0.2 mm per axis
        assert msgs[0]["live"]["window_frames"] == 4 and msgs[0]["live"]["jitter_mm"] > 0
    m = _ok(proc, type="AcceptRegistration")
    reg = proc.case.result("registration")
    assert m["done"] == "registration" and m["complete"] and m["next"] is None
    shown = m["results"]["registration"]
    assert shown["fre_mm"] == round(reg["fre_mm"], 4) and 0.005 < reg["fre_mm"] < 0.3
    assert np.allclose(proc.case.T_ct_patient()[:3, 3], T_CT_PATIENT[:3, 3], atol=0.3e-3)
    assert shown["tre_entry_mm"] == round(reg["tre_entry_mm"], 4)
    assert all(s["state"] == "done" for s in m["steps"]) and len(m["steps"]) == 11
    assert m["plan"]["fiducials"] == ["PLM1", "PLM2", "PLM3"] and m["plan"]["diameter_mm"] == 4.1
    assert proc.intent().step is None


def test_refused_and_bad_events_are_answered_to_the_sender(proc) -> None:
    out, reply = _send(proc, type="CapturePLM", name="PLM1")
    assert out["type"] == "procedure" and out["steps"][0]["state"] == "pending"
    assert reply["type"] == "procedure_error" and reply["event"] == "CapturePLM"
    assert "calibrate_digitizer_tip" in reply["error"]  # what is missing first
    out, reply = _send(proc, type="RecogniseMarker", role="robot")
    assert reply["error"].startswith("RecogniseMarker.role: got robot")
    out, reply = _send(proc, type="CapturePLM", name="PLM9")
    assert "fiducial: got PLM9, expected one of PLM1, PLM2, PLM3" in reply["error"]
    assert proc.on_text('{"type": "ack", "seq": 3}') == (None, None)  # not an event: not ours
    assert proc.on_text("not json") == (None, None)
    _ok(proc, type="InstallPatientMarker")
    _ok(proc, type="EnterPatient", patient={"patient_id": "X-1"})
    _ok(proc, type="RecogniseMarker", role="digitizer")
    out, reply = _send(proc, type="RecogniseMarker", role="tool")
    assert "during recognise_digitizer_marker" in reply["error"]
    assert out["active"] == "recognise_digitizer_marker"


def test_a_step_that_fails_on_frames_is_broadcast_and_left_pending(proc) -> None:
    _ok(proc, type="InstallPatientMarker")
    _ok(proc, type="EnterPatient", patient={"patient_id": "X-1"})
    _ok(proc, type="RecogniseMarker", role="patient")
    msgs = _feed(proc, [_frame(0.1 * k, patient=None) for k in range(CFG.recognise_max_frames)])
    err = [m for m in msgs if m["type"] == "procedure_error"]
    assert len(err) == 1 and err[0]["event"] == "frames"
    assert "marker 'L' (patient) recognition" in err[0]["error"]
    assert msgs[-2]["active"] is None and msgs[-2]["refused"] == err[0]["error"]
    assert proc.case.state.state["recognise_patient_marker"].value == "pending"


def test_an_unexpected_failure_is_no_traceback(proc, monkeypatch, caplog) -> None:
    def boom(event):
        raise RuntimeError("secret detail\nTraceback")

    monkeypatch.setattr(proc.session, "handle", boom)
    out, reply = _send(proc, type="Cancel")
    assert reply == {"type": "procedure_error", "event": "Cancel",
                     "error": "internal error (RuntimeError) handling Cancel"}  # fmt: skip
    assert "secret" not in caplog.text and out["type"] == "procedure"


def test_the_intent_follows_the_activity(proc) -> None:
    _through_recognition(proc)
    idle = proc.intent()
    assert idle.step == "calibrate_digitizer_tip" and idle.capture is None
    _ok(proc, type="StartPivot", role="digitizer", target_spread_deg=20)
    pivot = proc.intent()
    assert pivot.capture == "pivot" and pivot.attempt == 0 and pivot.seq > idle.seq
    assert math.isclose(pivot.spread, math.radians(20.0))
    _ok(proc, type="Cancel")
    assert proc.intent().capture is None and proc.intent().seq > pivot.seq


def test_summary_keeps_the_figures_and_never_the_patient() -> None:
    assert summary("patient_information", {"patient_id": "P-1"}) == {"entered": True}
    r = {"fre_mm": 0.123456789, "T_ct_patient_mm": [[1.0]], "tre_entry_mm": 0.2}
    assert summary("registration", r) == {"fre_mm": 0.1235, "tre_entry_mm": 0.2}


def test_the_panel_is_on_the_page_and_loads_nothing_remote() -> None:
    import re

    from navigation.station.server import STATIC

    html = (STATIC / "index.html").read_text(encoding="utf-8")
    assert 'id="procedure"' in html and "/static/procedure.js" in html
    for name in ("procedure.js", "procedure.css"):
        text = (STATIC / name).read_text(encoding="utf-8")
        assert not re.search(r"""(src|href|import|url\()[^\n]*["']?https?://""", text), name
    js = (STATIC / "procedure.js").read_text(encoding="utf-8")
    from navigation.station.operator_events import EVENTS

    sent = set(re.findall(r'\{ type: "([A-Za-z]+)"', js))
    assert sent == set(EVENTS), sent ^ set(EVENTS)  # every event has its button, no other


def _calibrate(proc: StationProcedure) -> None:
    """Steps 1–7 from page events and exact synthetic poses."""
    _through_recognition(proc)
    for role, b in (("digitizer", B_DTIP), ("tool", B_TIP)):
        _ok(proc, type="StartPivot", role=role)
        _feed(proc, [_frame(0.0, **{role: T}) for T in _pivot(b, math.radians(30.0))])
        _ok(proc, type="FinishPivot")
    _ok(proc, type="StartSpin")
    _feed(proc, [_frame(0.0, tool=T) for T in _pivot(B_TIP, 0.6, axis=U_DRILL)])
    assert _ok(proc, type="FinishSpin")["done"] == "calibrate_handpiece_tip"


def _capture(proc: StationProcedure, name: str, offset=(0.0, 0.0, 0.0)) -> dict:
    """PLM ``name`` digitized (exact poses) ``offset`` [m, patient frame] off its bead."""
    p = se3.apply(se3.invert(T_CT_PATIENT), proc.case.plan.fiducials[name]) + np.asarray(offset)
    R = se3.from_rotvec([2.8, 0.1, 0.0])[:3, :3]
    T = se3.make_transform(R, se3.apply(T_CAM_PATIENT, p) - R @ B_DTIP)
    _ok(proc, type="CapturePLM", name=name)
    frames = [_frame(0.01 * k, patient=T_CAM_PATIENT, digitizer=T) for k in range(30)]
    return _feed(proc, frames)[-1]


def test_a_refused_registration_names_the_fiducial_to_redo(proc) -> None:
    _calibrate(proc)
    for name in ("PLM1", "PLM2", "PLM3"):
        _capture(proc, name, (0.004, 0.0, 0.0) if name == "PLM2" else (0.0, 0.0, 0.0))
    m = _ok(proc, type="AcceptRegistration")
    assert m["done"] is None and m["redo"] == "digitize_plm2" and "FRE" in m["refused"]
    assert m["waiting"] == "CapturePLM PLM2 (re-digitize)" and "registration" not in m["results"]
    assert _capture(proc, "PLM2")["done"] == "digitize_plm2"
    m = _ok(proc, type="AcceptRegistration")
    assert m["refused"] is None and m["results"]["registration"]["redigitized"] == ["PLM2"]
    assert m["results"]["registration"]["fre_mm"] < 1e-3


def test_a_second_refusal_is_an_error_to_the_sender(proc) -> None:
    _calibrate(proc)
    off = np.array([0.004, 0.0, 0.0])
    for name in ("PLM1", "PLM2", "PLM3"):
        _capture(proc, name, off if name == "PLM2" else 0.0 * off)
    assert _ok(proc, type="AcceptRegistration")["redo"] == "digitize_plm2"
    _capture(proc, "PLM2", -off)
    out, reply = _send(proc, type="AcceptRegistration")
    assert reply["event"] == "AcceptRegistration" and "FRE" in reply["error"]
    assert out["steps"][-1]["state"] == "pending"
