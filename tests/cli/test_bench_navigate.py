"""``dentnav bench navigate``: input checks (one line, exit 2) and a tiny run's JSON against
its own accounting (frames displayed + dropped = the camera's frames of the window exactly,
each dropped frame one cause; the exposure → painted latency positive on one clock).  Nothing
about speed."""

from __future__ import annotations

import json
import os
import shutil

import pytest

from dentnav.cli import main
from navigation.station.pacing import SEND_DELAY

pytest.importorskip("aiohttp", reason="station extra: aiohttp")


@pytest.mark.parametrize(
    ("argv", "word"),
    [
        (["--clients", "0"], "--clients"),
        (["--clients", "9"], "--clients"),
        (["--seconds", "-1"], "--seconds"),
        (["--seconds", "0.03"], "two camera periods"),
        (["--rate", "nan"], "--rate"),
        (["--frames", "3"], "--frames"),
        (["--send-delay-ms", "-1"], "--send-delay-ms"),
        (["--send-delay-ms", "500"], "--send-delay-ms"),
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
    slots = d["rate_hz"] * d["seconds"]  # the window: a whole number of camera periods
    shown = d["fps_displayed"] * d["seconds"]
    assert slots == pytest.approx(round(slots), abs=1e-6) and shown == pytest.approx(round(shown))
    assert round(shown) + d["dropped_frames"] == round(slots), (shown, d["dropped_frames"], slots)
    (causes,) = d["drop_causes"]
    assert sum(causes.values()) == d["dropped_frames"], causes
    assert d["send_delay_ms"] == SEND_DELAY * 1e3 and d["sends"]["paced"] + d["sends"]["late"] > 0
    if shown > 0:
        assert 0.0 < d["latency_ms_min"] <= d["latency_ms_p50"] <= d["latency_ms_p95"]
    assert d["load"]["cpus"] == os.cpu_count()
    if shown > 0:
        assert d["meets_targets"] == (d["fps_displayed"] >= 48 and d["latency_ms_p95"] <= 30)
    else:
        assert d["meets_targets"] is False


@pytest.mark.parametrize(
    ("now_periods", "last", "buffered", "expected"),
    [
        (0.0, -1, True, 0),  # the first read: the frame exposed now
        (0.3, 0, True, 1),  # done early: wait for the next exposure
        (1.2, 0, True, 1),  # 0.2 periods late: frame 1 handed over late, not lost
        (1.2, 0, False, 2),  # no buffer: frame 1 lost, wait for 2
        (2.5, 0, True, 2),  # frame 1 overwritten by 2: 1 lost, 2 handed over
        (1.0, 0, True, 1),  # exactly at the exposure
        (1.0, 0, False, 1),
    ],
)
def test_the_replay_camera_hands_over_the_newest_exposed_frame(
    now_periods, last, buffered, expected
):
    from dentnav.cli._bench_replay import next_period

    period, t0 = 1.0 / 48.0, 1000.0
    assert next_period(t0 + now_periods * period, t0, period, last, buffered) == expected
