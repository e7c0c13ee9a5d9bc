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
    assert err.count("\n") == 1 and "--patient: got 3 points, expected 4 points" in err
    assert main(["register", "--ct", str(ct), "--patient", str(pat), "--target", "1,2"]) == 2
    assert "--target: got 1,2" in capsys.readouterr().err
    assert main(["register", "--ct", str(ct), "--patient", str(pat), "--fle", "-1"]) == 2
    assert "--fle: got -1" in capsys.readouterr().err
    dup = tmp_path / "dup.txt"
    dup.write_text("0 0 0\n0 0 0.2\n30 0 0\n0 30 0\n")
    assert main(["register", "--ct", str(dup), "--patient", str(pat)]) == 2
    assert "--ct fiducials[0] and --ct fiducials[1]" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text("{oops")
    assert main(["register", "--ct", str(ct), "--patient", str(bad)]) == 2
    assert "invalid JSON" in capsys.readouterr().err


# --- pairing by name, the FRE gate, the phantom's files, bad flags ----------------------------


@pytest.fixture(scope="module")
def phantom(tmp_path_factory):
    from planning.phantom import PhantomSpec, write_phantom

    return write_phantom(tmp_path_factory.mktemp("ph") / "ph", PhantomSpec(voxel=1e-3))


def _register(*argv):
    return main(["register", *map(str, argv)])


def _one_error_line(err):
    lines = [ln for ln in err.splitlines() if ln]
    assert len(lines) == 1 and lines[0].startswith("dentnav: error: "), err
    assert "Traceback" not in err
    return lines[0]


def test_reads_the_phantoms_fiducials_and_plan(capsys, phantom):
    assert _register("--ct", phantom.fiducials, "--patient", phantom.plan, "--json") == 0
    out = json.loads(capsys.readouterr().out)
    assert out["fiducials"] == ["PLM1", "PLM2", "PLM3"] and out["paired_by"] == "name"
    assert out["fre_mm"] < 1e-6 and out["accepted"] is True and out["max_fre_mm"] == 1.0


def test_reordered_file_is_paired_by_name(capsys, phantom, tmp_path):
    pts = json.loads(phantom.fiducials.read_text())["points_mm"]
    reordered = tmp_path / "reordered.json"
    reordered.write_text(json.dumps({k: pts[k] for k in ("PLM3", "PLM1", "PLM2")}))
    assert _register("--ct", phantom.fiducials, "--patient", reordered, "--json") == 0
    out = json.loads(capsys.readouterr().out)
    assert out["paired_by"] == "name" and out["fre_mm"] < 1e-6


def test_renamed_file_is_refused(capsys, phantom, tmp_path):
    pts = json.loads(phantom.fiducials.read_text())["points_mm"]
    renamed = tmp_path / "renamed.json"
    renamed.write_text(json.dumps(dict(zip("ABC", pts.values()))))
    assert _register("--ct", phantom.fiducials, "--patient", renamed) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "--patient points names: got ['A', 'B', 'C']" in line
    assert "missing ['PLM1', 'PLM2', 'PLM3']" in line


def test_fre_over_the_procedures_gate_is_refused_unless_forced(capsys, phantom, tmp_path):
    pts = list(json.loads(phantom.fiducials.read_text())["points_mm"].values())
    swapped = tmp_path / "swapped.json"  # no names: paired by order, two points swapped
    swapped.write_text(json.dumps([pts[1], pts[0], pts[2]]))
    assert _register("--ct", phantom.fiducials, "--patient", swapped) == 2
    err = capsys.readouterr().err
    assert "paired with --ct's by file order" in err  # the warning
    line = [ln for ln in err.splitlines() if ln.startswith("dentnav: error:")]
    assert len(line) == 1 and "Traceback" not in err
    assert "FRE: got 9.2" in line[0] and "expected ≤ --max-fre-mm 1 mm" in line[0]
    assert "--force" in line[0]
    assert _register("--ct", phantom.fiducials, "--patient", swapped, "--force", "--json") == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["accepted"] is False and "accepted by --force" in cap.err
    assert _register("--ct", phantom.fiducials, "--patient", swapped, "--max-fre-mm", "20") == 0
    capsys.readouterr()


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--fle", "1e308"], "--fle: got 1e+308, expected an RMS FLE 0–10 mm"),
        (["--fle", "nan"], "--fle: got nan"),
        (["--fle", "inf"], "--fle: got inf"),
        (["--fle", "-0.5"], "--fle: got -0.5"),
        (["--max-fre-mm", "0"], "--max-fre-mm: got 0"),
        (["--max-fre-mm", "nan"], "--max-fre-mm: got nan"),
        (["--target", "1e9,0,0"], "--target: got 1e9,0,0, expected CT coordinates in mm"),
        (["--target", "nan,0,0"], "--target: got nan,0,0"),
    ],
)
def test_bad_flags(capsys, phantom, flags, message):
    assert _register("--ct", phantom.fiducials, "--patient", phantom.fiducials, *flags) == 2
    assert message in _one_error_line(capsys.readouterr().err)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "--patient: got .*, expected a file, not a directory"),
        (b"", "empty file"),
        (b"\xff\xfe\x00", "not a text file"),
        (b'{"kind": "dentnav.other", "points_mm": {}}', "kind: got dentnav.other"),
        (b'{"PLM1": [1, 2, 3], "PLM2": [4, 5, 6], "PLM1 ": [7, 8, "x"]}', "points: got"),
    ],
)
def test_bad_patient_files(capsys, phantom, tmp_path, content, message):
    import re

    path = tmp_path / "p"
    if content is None:
        path.mkdir()
    else:
        path.write_bytes(content)
    assert _register("--ct", phantom.fiducials, "--patient", path) == 2
    assert re.search(message, _one_error_line(capsys.readouterr().err))
