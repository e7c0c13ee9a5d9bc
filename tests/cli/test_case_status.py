import json

from dentnav.cli import main
from planning.case import Case
from planning.patient import PatientInfo
from tests.planning.test_procedure import result_for


def make_case(d):
    case = Case.create(d, patient=PatientInfo("MRN-5", "Nowak^Jan"))
    for s in (
        "install_patient_marker",
        "recognise_patient_marker",
        "recognise_digitizer_marker",
        "calibrate_digitizer_tip",
    ):
        case.complete(s, result_for(s))
    return case


def test_status_text_and_json(tmp_path, capsys):
    make_case(tmp_path / "c")
    assert main(["case", "status", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert "next: 5 Recognise the handpiece marker" in out
    assert "Nowak" not in out and "MRN-5" not in out
    assert main(["case", "status", str(tmp_path / "c"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    states = {s["id"]: s["state"] for s in doc["steps"]}
    assert states["calibrate_digitizer_tip"] == "done" and states["digitize_plm1"] == "pending"
    assert doc["next_step"] == {
        "number": 5,
        "id": "recognise_handpiece_marker",
        "title": "Recognise the handpiece marker",
    }
    assert doc["entries"] == 5


def test_status_corrupted_then_recover(tmp_path, capsys):
    make_case(tmp_path / "c")
    victim = sorted((tmp_path / "c" / "journal").iterdir())[3]
    victim.write_text("{")
    assert main(["case", "status", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert victim.name in err and "recover" in err and err.count("\n") == 1
    assert main(["case", "status", str(tmp_path / "c"), "--recover"]) == 0
    out = capsys.readouterr().out
    assert "next: 4 Recognise the digitizer marker" in out and "set aside" in out


def test_status_not_a_case(tmp_path, capsys):
    assert main(["case", "status", str(tmp_path)]) == 2
    assert "no case.json found" in capsys.readouterr().err
