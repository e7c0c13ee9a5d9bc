import json
import logging
import os
import random
import signal
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from planning.case import Case
from planning.errors import CaseError, FileAccessError, InputError, ProcedureOrderError
from planning.patient import PatientInfo
from planning.phantom import default_plan
from planning.procedure import StepState
from tests.planning.test_procedure import result_for

ROOT = Path(__file__).resolve().parents[2]
PATIENT = PatientInfo("MRN-778899", "Kowalska^Anna", "1975-06-01", "F", "no allergies")


def run_to(case, stop=None):
    """Complete every step in order (until ``stop``)."""
    for s in case.procedure.steps:
        if s.id == stop:
            return
        if case.state.state[s.id] is not StepState.DONE:
            case.complete(s.id, PATIENT if s.id == "patient_information" else result_for(s.id))


def test_create_resume_and_results(tmp_path):
    d = tmp_path / "case"
    case = Case.create(d, patient=PATIENT, plan=default_plan())
    assert case.next_step.id == "install_patient_marker"
    run_to(case, stop="digitize_plm2")
    assert case.next_step.id == "digitize_plm2"
    again = Case.open(d)
    assert again.case_id == case.case_id and again.next_step.id == "digitize_plm2"
    assert again.patient == PATIENT
    assert again.plan.to_dict() == default_plan().to_dict()
    assert again.result("calibrate_digitizer_tip") == result_for("calibrate_digitizer_tip")
    run_to(again)
    T = np.eye(4)
    T[:3, 3] = [10.0, 20.0, 30.0]
    again.complete("registration", {"T_ct_patient_mm": T.tolist(), "fre_mm": 0.25})
    rec = again.add_record("tracking", {"lateral_mm": 0.4})
    assert rec.revisions == {"registration": 2, "calibrate_handpiece_tip": 1}
    final = Case.open(d)
    assert final.next_step is None and len(final.records) == 1
    np.testing.assert_allclose(final.T_ct_patient()[:3, 3], [0.01, 0.02, 0.03])
    np.testing.assert_allclose(final.digitized_points(), [[0.010, -0.005, 0.030]] * 3)
    s = final.summary()
    assert s["records"] == {"tracking": 1, "drilling": 0} and s["next_step"] is None
    assert "Kowalska" not in json.dumps(s) and "MRN-778899" not in json.dumps(s)


def test_files_are_private(tmp_path):
    d = tmp_path / "case"
    old = os.umask(0o022)
    try:
        case = Case.create(d, patient=PATIENT, plan=default_plan())
        run_to(case)
        case.add_record("drilling", {"depth_mm": 10.5})
    finally:
        os.umask(old)
    paths = [d, *d.rglob("*")]
    for p in paths:
        mode = stat.S_IMODE(os.stat(p).st_mode)
        assert mode == (0o700 if p.is_dir() else 0o600), p


def test_no_patient_identifiers_in_logs(tmp_path, caplog):
    with caplog.at_level(logging.DEBUG, logger="planning"):
        case = Case.create(tmp_path / "c", patient=PATIENT, plan=default_plan())
        run_to(case)
        case.complete("calibrate_digitizer_tip", result_for("calibrate_digitizer_tip"))
        Case.open(tmp_path / "c")
    text = caplog.text
    assert case.case_id in text and "invalidated digitize_plm1" in text
    for ident in ("MRN-778899", "Kowalska", "Anna", "1975-06-01", "allergies"):
        assert ident not in text


def test_order_enforced_and_bad_results(tmp_path):
    case = Case.create(tmp_path / "c", patient=PATIENT)
    with pytest.raises(
        ProcedureOrderError, match=r"step 11 registration: got needs 8 digitize_plm1"
    ):
        case.complete("registration", result_for("registration"))
    with pytest.raises(InputError, match=r"result\.marker"):
        case.complete("recognise_digitizer_marker", {"name": "T"})
    with pytest.raises(InputError, match=r"result\.birth_date|patient\.birth_date"):
        case.complete("patient_information", {"patient_id": "P", "birth_date": "1.1.1980"})
    with pytest.raises(ProcedureOrderError, match=r"tracking/drilling record"):
        case.add_record("tracking", {})
    assert len(case.entries) == 1 and len(list((tmp_path / "c" / "journal").iterdir())) == 1


def test_create_refuses_existing(tmp_path, monkeypatch):
    Case.create(tmp_path / "c")
    with pytest.raises(CaseError, match=r"already holds a case"):
        Case.create(tmp_path / "c")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "x.txt").write_text("x")
    monkeypatch.chdir(tmp_path)  # a relative name: errors cut a value at 80 characters
    with pytest.raises(FileAccessError, match=r"other holds 'x\.txt'"):
        Case.create("other")
    with pytest.raises(InputError, match=r"n_fiducials: got 4, expected 3, the plan's"):
        Case.create(tmp_path / "n", plan=default_plan(), n_fiducials=4)
    with pytest.raises(CaseError, match=r"no case\.json found"):
        Case.open(tmp_path / "other")


def _corrupt_cases(tmp_path):
    d = tmp_path / "c"
    case = Case.create(d, patient=PATIENT, plan=default_plan())
    run_to(case, stop="digitize_plm1")
    return d, sorted((d / "journal").iterdir())


@pytest.mark.parametrize("damage", ["truncate", "flip", "empty"])
def test_corrupted_entry_reported_and_untouched(tmp_path, damage):
    d, files = _corrupt_cases(tmp_path)
    victim = files[4]  # entry 5
    data = victim.read_bytes()
    if damage == "truncate":
        bad = data[: len(data) // 2]
    elif damage == "flip":
        bad = data.replace(b'"marker": "T"', b'"marker": "L"')
    else:
        bad = b""
    victim.write_bytes(bad)
    before = {p: p.read_bytes() for p in d.rglob("*") if p.is_file()}
    with pytest.raises(
        CaseError,
        match=rf"{victim.name}: got (truncated or corrupted|checksum "
        r"mismatch).*left untouched.*recover=True",
    ):
        Case.open(d)
    assert {p: p.read_bytes() for p in d.rglob("*") if p.is_file()} == before


def test_recover_sets_aside_and_keeps_the_good_state(tmp_path):
    d, files = _corrupt_cases(tmp_path)
    files[4].write_bytes(files[4].read_bytes()[:40])
    case = Case.open(d, recover=True)
    assert len(case.entries) == 4 and case.next_step.id == "recognise_handpiece_marker"
    assert any("set aside" in w for w in case.warnings)
    moved = sorted((d / "quarantine").rglob("*.json"))
    assert [p.name for p in moved] == [f.name for f in files[4:]]
    case.complete("recognise_handpiece_marker", {"marker": "Seven"})
    again = Case.open(d)  # a clean journal again, no recover needed
    assert (
        len(again.entries) == 5 and again.result("recognise_handpiece_marker")["marker"] == "Seven"
    )


def test_corrupted_case_and_plan_files(tmp_path):
    d, _ = _corrupt_cases(tmp_path)
    plan = d / "plan.json"
    plan.write_text(plan.read_text().replace("4.1", "4.2"))
    with pytest.raises(CaseError, match=r"plan\.json: got checksum mismatch"):
        Case.open(d)
    (d / "case.json").write_text('{"schema_version": 1, "kind": "dentnav.ca')
    with pytest.raises(CaseError, match=r"case\.json: got truncated or corrupted"):
        Case.open(d)


def test_journal_gap_and_inconsistent_entry(tmp_path):
    d, files = _corrupt_cases(tmp_path)
    files[2].unlink()
    with pytest.raises(CaseError, match=r"000004-.*got entry 4, expected entry 3"):
        Case.open(d)


def test_other_writer_detected(tmp_path):
    d = tmp_path / "c"
    a = Case.create(d, patient=PATIENT)
    b = Case.open(d)
    a.complete("install_patient_marker")
    with pytest.raises(CaseError, match=r"2 entries on disk, 1 loaded, expected no other process"):
        b.complete("install_patient_marker")


def test_attach_plan_once(tmp_path):
    case = Case.create(tmp_path / "c")
    assert case.plan is None
    case.attach_plan(default_plan())
    assert Case.open(tmp_path / "c").plan is not None
    with pytest.raises(CaseError, match=r"plan: got already attached"):
        case.attach_plan(default_plan())
    with pytest.raises(CaseError, match=r"step 11 registration: got pending"):
        case.result("registration")


CHILD = textwrap.dedent("""
    import random, sys
    sys.path.insert(0, sys.argv[3])
    from planning.case import Case
    from tests.planning.test_procedure import result_for
    case = Case.open(sys.argv[1])
    rng = random.Random(int(sys.argv[2]))
    print("ready", flush=True)
    while True:
        nxt = case.next_step
        if nxt is not None:
            e = case.complete(nxt.id, result_for(nxt.id))
        elif rng.random() < 0.5:
            e = case.add_record(rng.choice(["tracking", "drilling"]), {"t": rng.random()})
        else:
            step = rng.choice(["calibrate_digitizer_tip", "calibrate_handpiece_tip",
                               "recognise_patient_marker", "patient_information"])
            e = case.complete(step, result_for(step))
        print("done", e.seq, e.step, flush=True)
""")


def test_sigkill_while_saving_loses_no_completed_step(tmp_path):
    d = tmp_path / "case"
    Case.create(d, patient=PatientInfo("P1"))
    rng = random.Random(1234)
    reported: dict[int, str] = {}
    for round_ in range(5):
        proc = subprocess.Popen(
            [sys.executable, "-c", CHILD, str(d), str(round_), str(ROOT)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert proc.stdout.readline().strip() == "ready", proc.stderr.read()
        time.sleep(rng.uniform(0.02, 0.25))
        os.kill(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate(timeout=10)
        assert proc.returncode == -signal.SIGKILL
        for line in out.split("\n")[:-1]:  # the kill may cut the last line: whole lines only
            _, seq, step = line.split()
            reported[int(seq)] = step
        case = Case.open(d)  # loads: no corruption, whatever the kill interrupted
        on_disk = {e.seq: e.step for e in case.entries}
        for seq, step in reported.items():
            assert on_disk.get(seq) == step, f"round {round_}: completed entry {seq} lost"
        assert not case.warnings or all("leftover temporary" in w for w in case.warnings)
    assert len(reported) > 20  # the kills did land during a busy save loop
    case = Case.open(d)
    nxt = case.next_step
    if nxt is not None:  # resumes at the first incomplete step
        case.complete(nxt.id, result_for(nxt.id))
    assert Case.open(d).entries[-1].seq == len(case.entries)


def test_case_file_problems(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(FileAccessError, match=r"case directory: got .*expected a directory"):
        Case.create(tmp_path / "f")
    d, _ = _corrupt_cases(tmp_path)
    meta_path = d / "case.json"
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({**meta, "kind": "other"}))
    with pytest.raises(CaseError, match=r"case\.json: kind/schema_version: got \('other', 1\)"):
        Case.open(d)
    meta_path.write_text(json.dumps({k: v for k, v in meta.items() if k != "created"}))
    with pytest.raises(CaseError, match=r"case\.json: created: got missing"):
        Case.open(d)
    meta_path.write_text(json.dumps(meta))
    plan = (d / "plan.json").read_bytes()
    (d / "plan.json").unlink()
    with pytest.raises(CaseError, match=r"plan\.json: got missing, expected the case's plan file"):
        Case.open(d)
    broken = plan.replace(b'"units": "mm"', b'"units": "m"')
    (d / "plan.json").write_bytes(broken)
    import hashlib

    meta["plan"]["sha256"] = hashlib.sha256(broken).hexdigest()
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(CaseError, match=r"plan\.json: units: got m"):
        Case.open(d)


def test_forged_out_of_order_entry(tmp_path):
    from planning.journal import digest

    d = tmp_path / "c"
    Case.create(d)
    body = {
        "seq": 1,
        "step": "registration",
        "time": "t",
        "result": result_for("registration"),
        "revisions": {},
    }
    (d / "journal" / "000001-registration.json").write_text(
        json.dumps({**body, "sha256": digest(body)})
    )
    with pytest.raises(
        CaseError,
        match=r"000001-registration\.json: got .*needs 8 digitize_plm1.*"
        r"expected an entry consistent with the journal before it",
    ):
        Case.open(d)


def test_attach_plan_wrong_fiducial_count(tmp_path):
    case = Case.create(tmp_path / "c", n_fiducials=4)
    with pytest.raises(InputError, match=r"plan\.fiducials: got 3, expected 4 like the case"):
        case.attach_plan(default_plan())


def test_unsafe_plan_needs_explicit_override(tmp_path):
    import dataclasses

    from planning.errors import UnsafePlanError

    plan = default_plan()
    deep = dataclasses.replace(plan.implants[0], drill_depth=12.5e-3)
    unsafe = dataclasses.replace(plan, implants=(deep,))
    with pytest.raises(UnsafePlanError, match=r"nerve 'IAN left' clearance: got 0\.\d\d mm"):
        Case.create(tmp_path / "a", plan=unsafe)
    assert not (tmp_path / "a").exists()
    case = Case.create(tmp_path / "a", plan=unsafe, override_unsafe=True)
    assert case.meta["plan"]["safety_overridden"] is True
    b = Case.create(tmp_path / "b")
    with pytest.raises(UnsafePlanError, match=r"explicit override"):
        b.attach_plan(unsafe)
    b.attach_plan(unsafe, override_unsafe=True)
    assert Case.open(tmp_path / "b").meta["plan"]["safety_overridden"] is True
