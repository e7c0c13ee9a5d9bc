import json

import numpy as np

from dentnav.cli import main
from planning.case import Case
from planning.patient import PatientInfo
from planning.phantom import default_plan
from tests.planning.test_procedure import result_for


def full_case(d):
    case = Case.create(
        d,
        patient=PatientInfo("MRN-9", "Diaz^Ana", "1970-01-01", "F", "diabetic"),
        plan=default_plan(),
    )
    for s in case.procedure.steps:
        if s.id != "patient_information":
            case.complete(s.id, result_for(s.id))
    case.add_record("tracking", {"lateral_mm": 0.3})
    return case


def test_show_text(tmp_path, capsys):
    full_case(tmp_path / "c")
    assert main(["case", "show", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert "ID MRN-9 · Diaz^Ana · born 1970-01-01" in out and "notes: diabetic" in out
    assert "36 (lower left first molar): Ø 4.10 × 10.00 mm, drill 10.50 mm" in out
    assert "safety safe, min clearance nerve 2.51 mm" in out
    assert "tip [1.00, 2.00, 150.00] mm, RMS 0.120 mm" in out and "FRE 0.300 mm" in out
    assert "records  1 tracking, 0 drilling" in out and "next     tracking / drilling" in out
    assert main(["case", "show", str(tmp_path / "c"), "--no-patient"]) == 0
    out = capsys.readouterr().out
    assert "Diaz" not in out and "MRN-9" not in out and "diabetic" not in out


def test_show_json(tmp_path, capsys):
    full_case(tmp_path / "c")
    assert main(["case", "show", str(tmp_path / "c"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["patient"]["name"] == "Diaz^Ana"
    assert doc["plan"]["implants"][0]["site"] == 36 and doc["safety"]["safe"] is True
    np.testing.assert_allclose(doc["results"]["registration"]["T_ct_patient_mm"], np.eye(4))
    assert doc["records"] == {"tracking": 1, "drilling": 0}
    assert main(["case", "show", str(tmp_path / "c"), "--json", "--no-patient"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["patient"] is None and "patient_information" not in doc["results"]


def test_show_fresh_case(tmp_path, capsys):
    Case.create(tmp_path / "c")
    assert main(["case", "show", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert "patient  not entered yet (step 2)" in out and "plan     none attached" in out


def test_show_when_the_ct_folder_is_gone(tmp_path, capsys):
    import shutil

    from planning.phantom import PhantomSpec, write_phantom

    ph = write_phantom(tmp_path / "ph", PhantomSpec(voxel=1e-3))
    assert main(["case", "new", str(tmp_path / "c"), "--plan", str(ph.plan)]) == 0
    capsys.readouterr()
    assert Case.open(tmp_path / "c").ct.path == str(ph.ct_dir.resolve())
    assert main(["case", "show", str(tmp_path / "c"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ct_found"] is True
    shutil.rmtree(ph.ct_dir)
    assert main(["case", "show", str(tmp_path / "c")]) == 0
    cap = capsys.readouterr()
    assert "MISSING: folder gone or empty" in cap.out
    assert f"dentnav: warning: the case's CT folder {ph.ct_dir.resolve()} is gone" in cap.err
    assert main(["case", "show", str(tmp_path / "c"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ct_found"] is False
