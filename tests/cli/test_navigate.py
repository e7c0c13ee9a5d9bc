"""``dentnav navigate``: input checks (one line, exit 2), a short sim run and a replay."""

from __future__ import annotations

import json

import pytest

from dentnav.cli import main

pytest.importorskip("aiohttp", reason="station extra: aiohttp")


@pytest.mark.parametrize(
    ("argv", "word"),
    [
        (["--mode", "robot"], "--mode"),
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
    assert summary["frames"] > 10 and summary["host"] == "127.0.0.1"
    assert "station on http://127.0.0.1:" in out.err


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
