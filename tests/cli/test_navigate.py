"""``dentnav navigate``: input checks (one line, exit 2), a short sim run and a replay."""

from __future__ import annotations

import json

import pytest

from dentnav.cli import main

pytest.importorskip("aiohttp", reason="station extra: aiohttp")


@pytest.mark.parametrize(
    ("argv", "word"),
    [
        (["--mode", "arm"], "--mode"),
        (["--mode", "robot", "--case", "/nonexistent/case"], "--mode"),
        (["--host", "0.0.0.0"], "--host"),
        (["--host", "10.1.2.3", "--token", "short"], "--token"),
        (["--source", "cameras"], "--source"),
        (["--source", "sim", "extra"], "--source"),
        (["--source", "replay"], "--source"),
        (["--source", "replay", "/nonexistent/x.dnrec"], "replay"),
        (["--duration", "-1"], "--duration"),
        (["--duration", "nan"], "--duration"),
        (["--rate", "0"], "--rate"),
        (["--port", "70000"], "--port"),
        (["--case", "/nonexistent/case"], "--case"),
    ],
)
def test_bad_input_is_one_line_exit_2(argv, word, capsys):
    rc = main(["navigate", *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("dentnav: error: ") and word in err[0], err


def test_a_case_without_a_plan_is_refused(tmp_path, capsys):
    d = tmp_path / "not-a-case"
    d.mkdir()
    rc = main(["navigate", "--case", str(d), "--port", "0", "--duration", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("dentnav: error: ")


def test_short_sim_run(capsys):
    rc = main(["navigate", "--port", "0", "--duration", "1.5", "--json"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    summary = json.loads(out.out)
    # behaviour, not the machine's speed: the loop went on past its first frame, paced by the
    # 48 Hz camera (never ahead of it), and the summary agrees with itself
    frames, seconds = summary["frames"], summary["duration_s"]
    assert 2 <= frames <= 48.0 * seconds + 1 and seconds >= 1.5
    assert summary["rate_hz"] == pytest.approx(frames / seconds)
    assert summary["host"] == "127.0.0.1" and summary["port"] > 0 and summary["mode"] == "freehand"
    assert f"station on http://127.0.0.1:{summary['port']}/" in out.err


def test_replay_of_a_serve_recording(tmp_path, capsys):
    pytest.importorskip("pyigtl", reason="test extra: pyigtl")
    rec = tmp_path / "s.dnrec"
    # --duration is wall seconds: --frames gives the same recording on any machine
    rc = main(["serve", "--port", "0", "--frames", "48", "--fast", "--record", str(rec),
               "--no-frames"])  # fmt: skip
    assert rc == 0 and rec.is_file(), capsys.readouterr().err
    capsys.readouterr()
    rc = main(["navigate", "--source", "replay", str(rec), "--port", "0", "--json"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert json.loads(out.out)["frames"] > 10


def test_a_case_gives_the_plan_and_step_and_no_identifier_is_logged(tmp_path, capsys, caplog):
    import logging

    from planning.case import Case
    from planning.patient import PatientInfo
    from planning.phantom import make_phantom

    d = tmp_path / "case"
    plan = make_phantom().plan
    Case.create(d, patient=PatientInfo(patient_id="PID-4711", name="Jane Roe"), plan=plan)
    caplog.set_level(logging.DEBUG)
    rc = main(["navigate", "--case", str(d), "--port", "0", "--duration", "1.5", "--json"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    text = out.out + out.err + caplog.text
    assert "PID-4711" not in text and "Jane Roe" not in text


def test_the_case_step_is_in_the_frames(tmp_path):
    import argparse

    from dentnav.cli import navigate
    from planning.case import Case
    from planning.phantom import make_phantom

    d = tmp_path / "case"
    Case.create(d, plan=make_phantom().plan)
    args = argparse.Namespace(
        source=["sim"], case=str(d), mode="freehand", host="127.0.0.1", port=0, token=None,
        duration=1.0, rate=48.0, stray=0, seed=0, json=False,
    )  # fmt: skip
    srv = navigate.build(args)
    srv.start()
    try:
        assert srv.wait(60)
    finally:
        srv.close()
    msg = srv.latest()
    assert msg is not None and msg["step"].startswith("case: next step 1 ")
    assert "navigation (simulated freehand)" in msg["step"]
