import json

import pytest

from dentnav.cli import main
from planning.case import Case
from planning.phantom import PhantomSpec, write_phantom


@pytest.fixture(scope="module")
def phantom(tmp_path_factory):
    return write_phantom(tmp_path_factory.mktemp("ph") / "ph")


def test_new_with_patient_plan_and_ct(tmp_path, phantom, capsys):
    d = tmp_path / "case"
    argv = [
        "case",
        "new",
        str(d),
        "--patient-id",
        "MRN-1",
        "--name",
        "Doe^Jane",
        "--birth-date",
        "1980-02-03",
        "--sex",
        "F",
        "--plan",
        str(phantom.plan),
        "--ct",
        str(phantom.ct_dir),
        "--json",
    ]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["next_step"]["id"] == "install_patient_marker" and doc["plan"] is True
    assert doc["ct"]["series_uid"] == phantom.series_uid
    assert "Doe" not in json.dumps(doc) and "MRN-1" not in json.dumps(doc)
    case = Case.open(d)
    assert case.patient.name == "Doe^Jane" and case.state.state["patient_information"] == "done"


def test_new_from_json_flags_override(tmp_path, capsys):
    src = tmp_path / "p.json"
    src.write_text(json.dumps({"patient_id": "A1", "name": "Old", "sex": "M"}))
    assert main(["case", "new", str(tmp_path / "c"), "--from", str(src), "--name", "New"]) == 0
    assert "created case c-" in capsys.readouterr().out
    p = Case.open(tmp_path / "c").patient
    assert (p.patient_id, p.name, p.sex) == ("A1", "New", "M")


def test_new_without_patient(tmp_path, capsys):
    assert main(["case", "new", str(tmp_path / "c"), "--n-fiducials", "4"]) == 0
    case = Case.open(tmp_path / "c")
    assert case.patient is None and case.procedure.n_fiducials == 4


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--birth-date", "03.02.1980", "--patient-id", "X"], "--birth-date: got 03.02.1980"),
        (["--name", "Jane"], "--patient-id: got missing"),
        (["--sex", "Q", "--patient-id", "X"], "--sex: got Q"),
    ],
)
def test_new_bad_patient(tmp_path, capsys, extra, message):
    assert main(["case", "new", str(tmp_path / "c"), *extra]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


def test_new_refuses_unsafe_plan_unless_override(tmp_path, phantom, capsys):
    doc = json.loads(phantom.plan.read_text())
    doc["implants"][0]["drill_depth_mm"] = 12.5
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    assert main(["case", "new", str(tmp_path / "c"), "--plan", str(bad)]) == 2
    assert "nerve 'IAN left' clearance: got" in capsys.readouterr().err
    assert main(["case", "new", str(tmp_path / "c"), "--plan", str(bad), "--override"]) == 0
    assert "--override" in capsys.readouterr().err


def test_new_ct_mismatch_and_existing(tmp_path, phantom, capsys):
    other = write_phantom(tmp_path / "other", PhantomSpec(voxel=1e-3, seed=9))
    assert (
        main(
            [
                "case",
                "new",
                str(tmp_path / "c"),
                "--plan",
                str(phantom.plan),
                "--ct",
                str(other.ct_dir),
            ]
        )
        == 2
    )
    assert "--ct: got series" in capsys.readouterr().err
    assert main(["case", "new", str(tmp_path / "d")]) == 0
    assert main(["case", "new", str(tmp_path / "d")]) == 2
    assert "already holds a case" in capsys.readouterr().err


def test_new_bad_from_file(tmp_path, capsys):
    assert main(["case", "new", str(tmp_path / "c"), "--from", str(tmp_path / "none.json")]) == 2
    assert "cannot read" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    assert main(["case", "new", str(tmp_path / "c"), "--from", str(bad)]) == 2
    assert "bad.json: not valid JSON" in capsys.readouterr().err
    bad.write_text("[1]")
    assert main(["case", "new", str(tmp_path / "c"), "--from", str(bad)]) == 2
    assert "patient: got list, expected a JSON object" in capsys.readouterr().err


def _edited_plan(phantom, tmp_path, change):
    doc = json.loads(phantom.plan.read_text())
    change(doc)
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(doc))
    return path


def _one_error(capsys):
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("dentnav: error: ") and "Traceback" not in err
    return lines[0]


def test_implant_360_mm_outside_the_ct_refused_even_with_override(phantom, tmp_path, capsys):
    def move(doc):
        for key in ("entry_mm", "apex_mm"):
            doc["implants"][0][key][0] += 360.0

    plan = _edited_plan(phantom, tmp_path, move)
    for extra in ([], ["--override"]):
        argv = [
            "case",
            "new",
            str(tmp_path / "c"),
            "--plan",
            str(plan),
            "--ct",
            str(phantom.ct_dir),
        ]
        assert main([*argv, *extra]) == 2
        line = _one_error(capsys)
        assert "implant placement: expected every implant inside the CT" in line
        assert "lie outside the CT volume" in line
        assert not (tmp_path / "c").exists()
    assert main(["case", "new", str(tmp_path / "c"), "--plan", str(plan)]) == 2  # no CT at hand
    assert "mm from the nearest fiducial" in _one_error(capsys)


def test_plan_without_nerve_canal_needs_override(phantom, tmp_path, capsys):
    plan = _edited_plan(phantom, tmp_path, lambda d: d["safety"].update(nerves=[]))
    assert main(["case", "new", str(tmp_path / "c"), "--plan", str(plan)]) == 2
    line = _one_error(capsys)
    assert "plan safety: got incomplete, expected every clearance checked" in line
    assert "no nerve canal" in line and not (tmp_path / "c").exists()
    assert main(["case", "new", str(tmp_path / "c"), "--plan", str(plan), "--override"]) == 0
    assert "plan accepted by --override with its safety incompletely checked" in (
        capsys.readouterr().err
    )
    assert Case.open(tmp_path / "c").meta["plan"]["safety_overridden"] is True


@pytest.mark.parametrize("value", ["2", "13", "-1"])
def test_bad_fiducial_count(tmp_path, capsys, value):
    assert main(["case", "new", str(tmp_path / "c"), f"--n-fiducials={value}"]) == 2
    assert f"--n-fiducials: got {value}, expected 3 to 12" in _one_error(capsys)


def test_mr_series_is_not_accepted_as_ct(phantom, tmp_path, capsys):
    import shutil

    import pydicom

    mr = tmp_path / "mr"
    shutil.copytree(phantom.ct_dir, mr)
    for p in mr.glob("*.dcm"):
        ds = pydicom.dcmread(p)
        ds.Modality = "MR"
        ds.save_as(p)
    argv = ["case", "new", str(tmp_path / "c"), "--plan", str(phantom.plan), "--ct", str(mr)]
    assert main(argv) == 2
    assert "Modality: got MR, expected CT" in _one_error(capsys)
    assert main(["case", "new", str(tmp_path / "c"), "--ct", str(mr)]) == 2  # without a plan too
    assert "not a CT series" in _one_error(capsys)
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--birth-date", "2999-01-01"], "--birth-date: got 2999-01-01, expected a date"),
        (["--sex", "Q"], "--sex: got Q, expected one of F, M, O, U"),
    ],
)
def test_patient_flags_named_in_errors(tmp_path, capsys, flags, message):
    assert main(["case", "new", str(tmp_path / "c"), "--patient-id", "X", *flags]) == 2
    assert message in _one_error(capsys)


def test_non_utf8_patient_file(tmp_path, capsys):
    bad = tmp_path / "p.json"
    bad.write_bytes(b"\xff\xfe{}")
    assert main(["case", "new", str(tmp_path / "c"), "--from", str(bad)]) == 2
    assert "p.json: not UTF-8 text; expected a JSON object" in _one_error(capsys)
