import json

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
