import json

import pytest

from dentnav.cli import main
from planning.dicom import read_dicom_series


def test_phantom_writes_series_plan_and_fiducials(tmp_path, capsys):
    out = tmp_path / "ph"
    assert main(["phantom", "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["slices"] == 60 and doc["dims"] == [80, 120, 60]
    assert set(doc["fiducials_mm"]) == {"PLM1", "PLM2", "PLM3"}
    assert read_dicom_series(doc["ct_dir"]).series_uid == doc["series_uid"]
    assert json.loads((out / "plan.json").read_text())["ct"]["series_uid"] == doc["series_uid"]


def test_phantom_refuses_non_empty_dir(tmp_path, capsys):
    out = tmp_path / "ph"
    assert main(["phantom", "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["phantom", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("dentnav: error: --out:") and "--force" in err and "\n" not in err
    assert (
        main(["phantom", "--out", str(out), "--force", "--fiducials", "4", "--voxel-mm", "1"]) == 0
    )
    assert len(list((out / "ct").glob("*.dcm"))) == 30


def test_phantom_bad_voxel(tmp_path, capsys):
    assert main(["phantom", "--out", str(tmp_path / "x"), "--voxel-mm", "5"]) == 2
    assert "--voxel-mm: got 5" in capsys.readouterr().err


def _one_error(capsys):
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("dentnav: error: ") and "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize(
    ("flag", "value", "message"),
    [
        ("--seed", "-1", "--seed: got -1, expected an integer 0–4294967295"),
        ("--noise-hu", "nan", "--noise-hu: got nan, expected a finite σ 0–1000 HU"),
        ("--noise-hu", "inf", "--noise-hu: got inf"),
        ("--noise-hu", "-3", "--noise-hu: got -3"),
        ("--voxel-mm", "nan", "--voxel-mm: got nan"),
        ("--fiducials", "9", "--fiducials: got 9, expected 3 to 6 beads"),
        ("--voxel-mm", "0.1", "--voxel-mm: got 0.1 mm, 72 M voxels, expected at most 30 M"),
    ],
)
def test_bad_flags_write_nothing(tmp_path, capsys, flag, value, message):
    out = tmp_path / "ph"
    assert main(["phantom", "--out", str(out), f"{flag}={value}"]) == 2
    assert message in _one_error(capsys)
    assert not out.exists()  # no half-written ct/


def test_out_is_a_file(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    assert main(["phantom", "--out", str(tmp_path / "f")]) == 2
    assert "--out: got" in _one_error(capsys)
