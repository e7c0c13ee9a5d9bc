"""``dentnav pivot``: JSON keys and units, methods, one-line errors with exit status 2."""

import json
import math

import numpy as np
import pytest

from dentnav.cli import main
from navigation.calibration.pose_stack import save_poses
from navigation.sim.pivot import PivotSimulation


@pytest.fixture
def session(tmp_path):
    sim = PivotSimulation(max_tilt=math.radians(40))
    T = sim.poses(200, np.random.default_rng(0))
    return sim, T, save_poses(tmp_path / "pivot.txt", T)  # stored in mm


def run_json(capsys, *argv):
    assert main([*argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("method", ["algebraic", "sphere", "robust"])
def test_json_in_mm_and_degrees(capsys, session, method):
    sim, _, path = session
    out = run_json(capsys, "pivot", str(path), "--method", method)
    assert {
        "tip_offset_mm",
        "pivot_point_mm",
        "rms_mm",
        "rotation_spread_deg",
        "method",
        "poses",
    } <= set(out)
    assert out["method"] == method and out["poses"] == 200 and out["verdict"] == "good"
    assert np.linalg.norm(np.array(out["tip_offset_mm"]) - sim.tip_offset * 1000) < 0.3
    assert np.linalg.norm(np.array(out["pivot_point_mm"]) - sim.pivot_point * 1000) < 0.3
    assert 0.3 < out["rms_mm"] < 1.0 and 30 < out["rotation_spread_deg"] < 45
    assert out["inliers"] >= 195


def test_npy_in_metres_and_text_output(capsys, session, tmp_path):
    sim, T, _ = session
    np.save(tmp_path / "p.npy", T)
    out = run_json(capsys, "pivot", str(tmp_path / "p.npy"), "--units", "m")
    assert np.linalg.norm(np.array(out["tip_offset_mm"]) - sim.tip_offset * 1000) < 0.3
    assert main(["pivot", str(tmp_path / "p.npy"), "--units", "m"]) == 0
    text = capsys.readouterr().out
    assert "tip offset  [mm]" in text and "rotation spread" in text


def test_errors_are_one_line_exit_2(capsys, session, tmp_path):
    path = session[2]
    assert main(["pivot", str(path), "--units", "m"]) == 2  # mm file read as metres
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "were mm given" in err
    (tmp_path / "bad.txt").write_text("1 0 0 0\n0 1 0 0\n0 0 1 0\n")
    assert main(["pivot", str(tmp_path / "bad.txt")]) == 2
    assert "expected a non-zero multiple of 4" in capsys.readouterr().err
    save_poses(
        tmp_path / "narrow.txt", PivotSimulation(max_tilt=0.1).poses(40, np.random.default_rng(1))
    )
    assert main(["pivot", str(tmp_path / "narrow.txt")]) == 2
    assert "rotation spread: got" in capsys.readouterr().err
    assert main(["pivot", str(tmp_path / "narrow.txt"), "--min-spread-deg", "3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["verdict"] == "marginal"
    assert main(["pivot", str(tmp_path / "missing.txt")]) == 2
    assert "expected an existing file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["pivot", str(path), "--method", "magic"])
