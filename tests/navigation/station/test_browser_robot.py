"""Robot mode in a real browser: the station page's hold, e-stop, abort and acknowledge buttons reach
the simulated robot's supervisor (``dentnav navigate --mode robot``), and the page shows the
supervisor's state and cause.  Clicks are real (selenium), the supervisor is read from the
server side; nothing about speed.  Skips without Chromium as the other browser tests do."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import pytest

from tests.navigation.station.browser import WAIT, artifacts_dir, driver, require_browser

pytest.importorskip("pybullet")

READ = """
const t = (id) => document.getElementById(id).textContent;
return {state: t('robot-state'), cause: t('robot-cause'), result: t('robot-result'),
        hidden: document.getElementById('robot').hidden, seq: t('seq'), step: t('step')};
"""


@pytest.fixture(scope="module")
def robot_station():
    require_browser()
    from dentnav.cli import navigate

    ns = argparse.Namespace(
        source=["sim"], case=None, mode="robot", host="127.0.0.1", port=0, token=None,
        duration=None, rate=48.0, stray=0, seed=0, json=False,
    )  # fmt: skip
    srv = navigate.build(ns)
    srv.start()
    yield srv
    srv.close()


@pytest.fixture(scope="module")
def page(robot_station):
    d = driver(require_browser())
    host, port = robot_station.address
    d.get(f"http://{host}:{port}/")
    yield d
    d.quit()


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory) -> Path:
    return artifacts_dir(tmp_path_factory, "station-robot-screenshots")


def _wait(d, cond, what: str, timeout: float = WAIT) -> dict:
    t_end = time.monotonic() + timeout
    last = None
    while time.monotonic() < t_end:
        last = d.execute_script(READ)
        if cond(last):
            return last
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}; page shows {last}")


def _sup(srv):
    return srv.control.session.supervisor


def _click(d, name: str) -> None:
    d.find_element("id", f"btn-{name}").click()


def test_the_page_shows_the_supervisor_state(page, robot_station):
    s = _wait(page, lambda s: s["state"] not in ("—", ""), "the robot's state")
    assert not s["hidden"]
    assert s["state"] in {"approach", "align", "drill", "dwell", "retract", "done", "hold"}
    assert "simulated robot" in s["step"]


def test_hold_then_acknowledge(page, robot_station):
    srv = robot_station
    _wait(page, lambda s: s["state"] in ("approach", "align", "drill", "dwell"), "an active state")
    n0 = len(srv.commands)
    _click(page, "hold")
    _wait(page, lambda s: s["result"].startswith("hold: ok"), "the hold's acknowledgement")
    reply = srv.commands[n0]
    assert reply["command"] == "hold" and reply["ok"]
    sup = _sup(srv)
    # the supervisor holds at the next tick; the page shows it with its cause
    _wait(page, lambda s: s["state"] == "hold" and "operator hold" in s["cause"], "HOLD shown")
    assert sup.state.value == "hold" and "operator hold" in (sup.hold_cause or "")
    _click(page, "ack")
    _wait(page, lambda s: s["result"].startswith("ack: ok"), "the release's acknowledgement")
    assert srv.commands[-1]["command"] == "ack" and srv.commands[-1]["ok"]
    assert "hold released" in srv.commands[-1]["message"]
    _wait(page, lambda s: s["state"] != "hold", "the supervisor to resume")
    assert sup.state.value in {"approach", "align", "drill", "dwell", "retract", "done"}


def _to_working_state(page, srv) -> None:
    """A working state (approach / align / drill / dwell): a finished run is reset and
    started again from the page."""
    sup = _sup(srv)
    if sup.state.value == "done":
        _click(page, "ack")
        _wait(page, lambda s: s["result"].startswith("ack: ok"), "the reset / retry")
    if sup.state.value == "idle":
        _click(page, "start")
        _wait(page, lambda s: s["result"].startswith("start: ok"), "the start")
    _wait(page, lambda s: s["state"] in ("approach", "align", "drill", "dwell"), "an active state")


def test_abort_ends_a_hold_with_a_retract_and_ack_retries(page, robot_station):
    """The way out of a hold that will not resume (a latched monitor with the bur in bone):
    ``abort`` retracts straight out along the drill's axis from the hold; after it, ``ack``
    retries."""
    srv = robot_station
    sup = _sup(srv)
    _to_working_state(page, srv)
    _click(page, "hold")
    _wait(page, lambda s: s["state"] == "hold", "HOLD shown")
    _click(page, "abort")
    _wait(page, lambda s: s["result"].startswith("abort: ok"), "the abort's acknowledgement")
    reply = srv.commands[-1]
    assert reply["command"] == "abort" and reply["ok"] and "drill's axis" in reply["message"]
    assert reply["robot"]["state"] == "retract"  # answered with the resulting state
    abort = [tr for tr in sup.transitions if tr.reason.cause.value == "operator abort"][-1]
    assert (abort.from_state.value, abort.to_state.value) == ("hold", "retract")
    assert sup.abort_reason.cause.value == "operator abort"
    assert sup.abort_cause == "operator abort (station)" and not sup.operator_hold
    s = _wait(page, lambda s: s["state"] in ("retract", "done"), "RETRACT shown")
    assert "operator abort (station)" in s["cause"]
    _wait(page, lambda s: s["state"] == "done", "the retract to the standoff", timeout=3 * WAIT)
    _click(page, "abort")  # nothing to abort once done: refused, and said so
    _wait(page, lambda s: s["result"].startswith("abort: refused"), "the refused abort")
    assert "nothing to abort in state done" in srv.commands[-1]["message"]
    _click(page, "ack")
    _wait(page, lambda s: s["result"].startswith("ack: ok"), "the retry")
    assert "retry acknowledged" in srv.commands[-1]["message"]
    assert sup.state.value in {"approach", "align", "drill", "dwell", "hold"}


def test_estop_reaches_the_supervisor_and_ack_resets_it(page, robot_station, artifacts):
    srv = robot_station
    _click(page, "estop")
    s = _wait(page, lambda s: s["result"].startswith("estop: ok"), "the e-stop's acknowledgement")
    reply = srv.commands[-1]
    assert reply["command"] == "estop" and reply["ok"]
    assert reply["robot"]["state"] == "fault"  # acknowledged with the resulting state
    sup = _sup(srv)
    assert sup.state.value == "fault" and sup.abort_cause == "operator e-stop"
    s = _wait(page, lambda s: s["state"] == "fault", "FAULT shown")
    assert "operator e-stop" in s["cause"]
    page.save_screenshot(str(artifacts / "station-robot-estop.png"))
    _click(page, "hold")  # nothing to hold in fault: refused, and said so
    _wait(page, lambda s: s["result"].startswith("hold: refused"), "the refused hold")
    assert sup.state.value == "fault"
    _click(page, "ack")
    s = _wait(page, lambda s: s["result"].startswith("ack: ok"), "the reset's acknowledgement")
    assert srv.commands[-1]["robot"]["state"] == "idle" and sup.state.value == "idle"
    _wait(page, lambda s: s["state"] == "idle", "IDLE shown")
    _click(page, "start")
    _wait(page, lambda s: s["result"].startswith("start: ok"), "the start")
    # a working state (or a hold): by the time it is read, a fast machine may already drill
    assert sup.state.value in {"approach", "align", "drill", "dwell", "hold"}
