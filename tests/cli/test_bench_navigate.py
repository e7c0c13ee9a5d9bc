"""``dentnav bench navigate``: input checks (one line, exit 2) and a tiny run's JSON against
its own accounting (frames displayed + dropped = the camera's frames of the window; the
exposure → painted latency positive on one clock).  Nothing about speed."""

from __future__ import annotations

import json
import os
import shutil

import pytest

from dentnav.cli import main

pytest.importorskip("aiohttp", reason="station extra: aiohttp")


@pytest.mark.parametrize(
    ("argv", "word"),
    [
        (["--clients", "0"], "--clients"),
        (["--clients", "9"], "--clients"),
        (["--seconds", "-1"], "--seconds"),
        (["--rate", "nan"], "--rate"),
        (["--frames", "3"], "--frames"),
    ],
)
def test_bad_input_is_one_line_exit_2(argv, word, capsys):
    rc = main(["bench", "navigate", *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("dentnav: error: ") and word in err[0], err


def test_a_tiny_run_accounts_for_every_frame(capsys):
    if not (shutil.which("chromium") and shutil.which("chromedriver")):
        if os.environ.get("CI") == "true":
            pytest.fail("chromium and chromium-driver are needed (CI=true, see .ci/run)")
        pytest.skip("chromium and chromium-driver are needed")
    pytest.importorskip("selenium")
    argv = ["bench", "navigate", "--json", "--clients", "1", "--seconds", "2", "--warmup",
            "2", "--frames", "20", "--no-views"]  # fmt: skip
    rc = main(argv)
    out = capsys.readouterr()
    assert rc == 0, out.err
    d = json.loads(out.out)
    for key in ("fps_displayed", "latency_ms_p50", "latency_ms_p95", "dropped_frames", "clients"):
        assert key in d, key
    assert d["clients"] == 1 and len(d["fps_displayed_clients"]) == 1
    slots = d["rate_hz"] * d["seconds"]
    shown = d["fps_displayed"] * d["seconds"]
    assert abs(shown + d["dropped_frames"] - slots) <= 1.0, (shown, d["dropped_frames"], slots)
    if shown > 0:
        assert 0.0 < d["latency_ms_min"] <= d["latency_ms_p50"] <= d["latency_ms_p95"]
    assert d["load"]["cpus"] == os.cpu_count()
    if shown > 0:
        assert d["meets_targets"] == (d["fps_displayed"] >= 48 and d["latency_ms_p95"] <= 30)
    else:
        assert d["meets_targets"] is False
