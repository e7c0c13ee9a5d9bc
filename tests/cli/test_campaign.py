"""``dentnav campaign``: a real 2-trial freehand campaign (keys, files), the robot mode's
hand-off, and one-line errors for bad input."""

from __future__ import annotations

import json
import sys
import types

import pytest

from dentnav.cli import main

KEYS = [f"{m}_{s}" for m in ("entry_mm", "apex_mm", "angle_deg", "depth_mm")
        for s in ("mean", "sd", "p95", "max")]  # fmt: skip


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    out = tmp_path_factory.mktemp("campaign")
    capture = pytest.MonkeyPatch()
    import io

    buf = io.StringIO()
    capture.setattr(sys, "stdout", buf)
    try:
        rc = main(["campaign", "--mode", "freehand", "--trials", "2", "--seed", "3", "--json",
                   "--out", str(out)])  # fmt: skip
    finally:
        capture.undo()
    return rc, json.loads(buf.getvalue()), out


def test_two_trials_report_the_keys(campaign):
    rc, res, _ = campaign
    assert rc == 0
    for key in [*KEYS, "depth_stop_violations", "trials", "mode", "seconds"]:
        assert key in res, key
    assert res["mode"] == "freehand" and res["trials"] == 2 and res["failed"] == 0
    assert res["seconds"] > 0
    for m in ("entry_mm", "apex_mm", "angle_deg", "depth_mm"):
        assert 0.0 <= res[f"{m}_mean"] <= res[f"{m}_max"]
        assert res[f"{m}_p95"] <= res[f"{m}_max"] + 1e-12
    assert res["entry_mm_max"] < 3.0 and res["angle_deg_max"] < 10.0  # freehand, not chaos
    assert 0 <= res["depth_stop_violations"] <= 2
    assert "per_trial" not in res  # the summary only; the file has the trials


def test_the_error_model_is_echoed_and_the_display_checked_against_truth(campaign):
    """The default --errors realistic is echoed in full; the display's error against the
    true tip and the 95 % coverage of its predicted uncertainty are reported."""
    _, res, _ = campaign
    e = res["errors"]
    assert e["stereo_calibration"] == "calibrated" and e["led_position_error_mm"] == 0.05
    assert e["not_modelled"] and e["sources"]["camera_fps"].startswith("Point Grey")
    assert 0.1 < res["display_error_mm_mean"] < res["display_error_mm_p95"] < 6.0
    assert 0.5 <= res["coverage_95_frames"] <= 1.0
    assert res["coverage_95"] in (0.0, 0.5, 1.0)


def test_bad_error_models(capsys, tmp_path):
    assert main(["campaign", "--trials", "1", "--errors", str(tmp_path / "none.json")]) == 2
    assert "--errors: got" in capsys.readouterr().err
    assert main(["campaign", "--trials", "1", "--mode", "robot", "--workers", "0"]) == 2
    assert "--workers: got 0, expected an integer 1–64" in capsys.readouterr().err


def test_out_dir_has_the_json_and_the_histogram(campaign):
    _, res, out = campaign
    data = json.loads((out / "campaign_freehand.json").read_text())
    assert data["entry_mm_mean"] == pytest.approx(res["entry_mm_mean"])
    assert len(data["per_trial"]) == 2
    assert data["per_trial"][0]["deviation"]["entry_mm"] >= 0.0
    png = (out / "campaign_freehand_hist.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    assert not list(out.glob("*.tmp*"))


@pytest.mark.parametrize("bad", ["0", "-3", "abc", "2.5", "100000"])
def test_bad_trials_is_a_one_line_error(capsys, bad):
    assert main(["campaign", "--trials", bad]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dentnav: error: --trials:")


def test_bad_seed_and_out(capsys, tmp_path):
    assert main(["campaign", "--trials", "1", "--seed", "x"]) == 2
    assert "--seed" in capsys.readouterr().err
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["campaign", "--trials", "1", "--out", str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "a directory" in err[0]


def test_robot_mode_without_the_robot_campaign(capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "robot.sim.campaign", None)  # import fails
    assert main(["campaign", "--mode", "robot", "--trials", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "robot campaign not available" in err[0]


def test_robot_mode_hands_over_and_adds_mode_and_seconds(capsys, monkeypatch):
    calls = {}

    def run_campaign(trials, seed, motion=True):  # no **kwargs: only known options passed
        calls.update(trials=trials, seed=seed, motion=motion)
        return {k: 0.1 for k in KEYS} | {"depth_stop_violations": 0, "trials": trials}

    fake = types.ModuleType("robot.sim.campaign")
    fake.run_campaign = run_campaign
    monkeypatch.setitem(sys.modules, "robot.sim.campaign", fake)
    assert main(["campaign", "--mode", "robot", "--trials", "3", "--seed", "7", "--json",
                 "--no-motion"]) == 0  # fmt: skip
    res = json.loads(capsys.readouterr().out)
    assert calls == {"trials": 3, "seed": 7, "motion": False}
    assert res["mode"] == "robot" and res["trials"] == 3 and res["seconds"] >= 0
    assert all(k in res for k in KEYS)


def test_unwritable_out_fails_before_any_trial(capsys, tmp_path, monkeypatch):
    import navigation.sim.campaign as sim

    def never(*args, **kwargs):
        raise AssertionError("a trial ran before --out was checked")

    monkeypatch.setattr(sim, "run_campaign", never)
    (tmp_path / "file").write_text("x")
    assert main(["campaign", "--trials", "50", "--out", str(tmp_path / "file" / "sub")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dentnav: error: --out: got ")
    assert "expected a writable directory" in err[0]


def test_out_check_creates_and_probes(tmp_path):
    from dentnav.cli.campaign import check_out_dir
    from planning.errors import FileAccessError

    out = check_out_dir(str(tmp_path / "a" / "b"))
    assert out.is_dir() and not list(out.iterdir())  # the probe left nothing
    import os

    if os.geteuid() != 0:  # root writes anywhere
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        with pytest.raises(FileAccessError, match=r"--out: got .*expected a writable directory"):
            check_out_dir(str(ro))


@pytest.mark.parametrize("value", ["nan", "inf", "-0.1"])
def test_bad_centroid_noise(capsys, value):
    assert main(["campaign", "--trials", "1", f"--centroid-noise-px={value}"]) == 2
    assert f"--centroid-noise-px: got {value}" in capsys.readouterr().err


def test_robot_mode_is_given_the_error_model(capsys, monkeypatch):
    got = {}

    def run_campaign(trials, seed, **options):
        got.update(options)
        return {k: 0.1 for k in KEYS} | {"depth_stop_violations": 0, "trials": trials}

    fake = types.ModuleType("robot.sim.campaign")
    fake.run_campaign = run_campaign
    monkeypatch.setitem(sys.modules, "robot.sim.campaign", fake)
    assert main(["campaign", "--mode", "robot", "--trials", "1", "--json",
                 "--errors", "ideal"]) == 0  # fmt: skip
    res = json.loads(capsys.readouterr().out)
    assert got["errors"].bur_length_error_mm == 0.0 and got["errors"].centroid_noise_px == 0.0
    assert "bur_length_error_mm" in res["errors"]["applied"]
    assert res["errors"]["joint_offset_deg"] == 0.0 and "note" not in res["errors"]


def test_fault_campaign_from_the_cli(capsys, tmp_path):
    """``--mode robot --faults camera_bump --trials 1``: one seeded camera bump in the closed
    loop, detected and held without sideways travel in bone; every scenario written with --out,
    its ``fault`` the type and the drawn parameters."""
    assert main(["campaign", "--mode", "robot", "--faults", "camera_bump", "--trials", "1",
                 "--seed", "3", "--json", "--out", str(tmp_path)]) == 0  # fmt: skip
    s = json.loads(capsys.readouterr().out)
    assert s["trials"] == 1 and s["unsafe_trials"] == 0 and s["seed"] == 3
    bump = s["per_fault"]["camera_bump"]
    assert bump["detected"] == 1 and bump["max_sideways_mm"] < 0.5
    assert bump["max_peak_accel_ratio"] <= 1.0 + 1e-9
    rows = json.loads((tmp_path / "campaign_faults.json").read_text())["trials"]
    assert [r["fault"]["type"] for r in rows] == ["camera_bump"]
    assert 0.05 <= rows[0]["fault"]["angle_deg"] <= 1.0 and 0.3 <= rows[0]["fault"]["shift_mm"] <= 5
    assert {"reaction_ms", "max_overshoot_mm", "max_excursion_mm", "outcome"} <= set(rows[0])


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--faults", "all"], "--faults: got --mode freehand, expected --mode robot"),
        (["--mode", "robot", "--faults", "2"], "--faults: got 2, expected all or a comma list"),
        (["--mode", "robot", "--faults", "camera_bump,quake"], "--faults: got camera_bump,quake"),
        (["--mode", "robot", "--faults", "all", "--trials", "0"], "--trials: got 0"),
        (["--mode", "robot", "--faults", "all", "--workers", "0"], "--workers: got 0"),
    ],
)
def test_bad_fault_campaign_flags(capsys, argv, message):
    assert main(["campaign", *argv]) == 2
    assert message in capsys.readouterr().err
