"""``dentnav register``: JSON keys in mm, TRE with given / estimated FLE, one-line errors."""

import json

import numpy as np
import pytest

from dentnav.cli import main
from navigation.calibration.registration import Registration, predict_tre
from planning import se3

CT_MM = np.array([[30.0, 20.0, 10.0], [-28.0, 22.0, 12.0], [2.0, -25.0, 18.0], [0.0, 30.0, -10.0]])


@pytest.fixture
def files(tmp_path):
    rng = np.random.default_rng(0)
    T = se3.random_transform(rng, max_translation=0.2)
    pat_m = se3.apply(se3.invert(T), CT_MM / 1000) + rng.normal(scale=0.1e-3, size=(4, 3))
    ct = tmp_path / "ct.txt"
    ct.write_text("\n".join(f"PLM{i + 1} {x} {y} {z}" for i, (x, y, z) in enumerate(CT_MM)))
    pat = tmp_path / "patient.json"
    pat.write_text(json.dumps((pat_m * 1000).tolist()))
    return T, pat_m, ct, pat


def test_json_keys_and_units(capsys, files):
    T, pat_m, ct, pat = files
    assert (
        main(
            [
                "register",
                "--ct",
                str(ct),
                "--patient",
                str(pat),
                "--target",
                "12,4,-5",
                "--fle",
                "0.25",
                "--json",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    ref = Registration.fit(CT_MM / 1000, pat_m)
    np.testing.assert_allclose(out["T_ct_patient"], se3.to_mm(ref.T_ct_patient), atol=1e-9)
    assert np.abs(np.array(out["T_ct_patient"])[:3, 3] - T[:3, 3] * 1000).max() < 1.0
    assert out["fre_mm"] == pytest.approx(ref.fre * 1000)
    np.testing.assert_allclose(out["fre_per_fiducial_mm"], ref.fre_per_fiducial * 1000)
    assert out["fiducials"] == ["PLM1", "PLM2", "PLM3", "PLM4"]
    tre = predict_tre(CT_MM / 1000, np.array([12, 4, -5]) / 1000, 0.25e-3) * 1000
    assert out["tre_predicted_mm"] == pytest.approx(tre)
    assert out["fle_mm"] == 0.25 and out["fle_source"] == "given"


def test_estimated_fle_and_text_output(capsys, files):
    *_, ct, pat = files
    out = main(["register", "--ct", str(ct), "--patient", str(pat), "--json"])
    assert out == 0
    res = json.loads(capsys.readouterr().out)
    assert res["tre_predicted_mm"] is None and res["fle_source"] == "estimated"
    assert res["fle_mm"] == pytest.approx(res["fre_mm"] / np.sqrt(1 - 2 / 4))
    assert main(["register", "--ct", str(ct), "--patient", str(pat), "--target", "0,0,0"]) == 0
    text = capsys.readouterr().out
    assert "FRE" in text and "predicted TRE" in text and "PLM4" in text


def test_errors_are_one_line_exit_2(capsys, files, tmp_path):
    *_, ct, pat = files
    short = tmp_path / "short.txt"
    short.write_text("1 2 3\n4 5 6\n7 8 10\n")
    assert main(["register", "--ct", str(ct), "--patient", str(short)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "points_patient: got 3 points, expected 4 points" in err
    assert main(["register", "--ct", str(ct), "--patient", str(pat), "--target", "1,2"]) == 2
    assert "--target: got 1,2" in capsys.readouterr().err
    assert main(["register", "--ct", str(ct), "--patient", str(pat), "--fle", "-1"]) == 2
    assert "--fle: got -1" in capsys.readouterr().err
    dup = tmp_path / "dup.txt"
    dup.write_text("0 0 0\n0 0 0.2\n30 0 0\n0 30 0\n")
    assert main(["register", "--ct", str(dup), "--patient", str(pat)]) == 2
    assert "points_ct[0] and points_ct[1]" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text("{oops")
    assert main(["register", "--ct", str(ct), "--patient", str(bad)]) == 2
    assert "invalid JSON" in capsys.readouterr().err
