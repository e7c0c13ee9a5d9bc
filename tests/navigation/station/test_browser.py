"""The station in a real browser: headless Chromium (Debian ``chromium`` + ``chromium-driver``)
driven by selenium, WebGL2 through SwiftShader, against a live server with the simulated
freehand source.  Assertions are on DOM text, compared with the server's own messages;
nothing about speed.  Without Chromium the tests skip, except under ``CI=true`` where they
fail (``.ci/run`` installs it).  Screenshots go to ``$DENTNAV_ARTIFACTS`` (default: pytest's
temporary directory)."""

from __future__ import annotations

import argparse
import math
import threading
import time
from pathlib import Path

import pytest

from tests.navigation.station.browser import WAIT, artifacts_dir, driver, require_browser

READ = """
const t = (id) => document.getElementById(id).textContent;
const rows = [...document.querySelectorAll('#markers tbody tr')].map((r) => ({
  role: r.dataset.role, status: r.querySelector('.status').textContent,
  age: r.querySelector('.age').textContent, stale: r.querySelector('.stale').textContent }));
return {seq: t('seq'), lateral: t('lateral'), angle: t('angle'), depth: t('depth'),
        remaining: t('remaining'), banner: t('banner'), step: t('step'), conn: t('conn'),
        webgl: t('webgl'), reconnects: t('reconnects'), zone: t('zone'), markers: rows,
        lateral_pm: t('lateral-pm'), depth_pm: t('depth-pm'), remaining_pm: t('remaining-pm'),
        ellipse: (() => { const e = document.querySelector('#bullseye ellipse');
          return e ? {vis: e.getAttribute('visibility'), rx: +e.getAttribute('rx'),
                      ry: +e.getAttribute('ry')} : null; })()};
"""


@pytest.fixture(scope="module")
def browser_paths() -> tuple[str, str]:
    return require_browser()


_driver = driver


def _server(occlusions=()):
    from dentnav.cli import navigate

    ns = argparse.Namespace(
        source=["sim"], case=None, mode="freehand", host="127.0.0.1", port=0, token=None,
        duration=None, rate=48.0, stray=0, seed=0, json=False,
    )  # fmt: skip
    srv = navigate.build(ns, occlusions=occlusions)
    srv.start()
    return srv


@pytest.fixture(scope="module")
def station(browser_paths):
    srv = _server()
    yield srv
    srv.close()


@pytest.fixture(scope="module")
def page(station, browser_paths):
    d = _driver(browser_paths)
    host, port = station.address
    d.get(f"http://{host}:{port}/")
    yield d
    d.quit()


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory) -> Path:
    return artifacts_dir(tmp_path_factory, "station-screenshots")


def _read(d) -> dict:
    return d.execute_script(READ)


def _wait(d, cond, what: str, timeout: float = WAIT) -> dict:
    t_end = time.monotonic() + timeout
    last = None
    while time.monotonic() < t_end:
        last = _read(d)
        if cond(last):
            return last
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}; page shows {last}")


def _seq(s: dict) -> int:
    return int(s["seq"]) if s["seq"].isdigit() else -1


def _close(text: str, value: float | None) -> bool:
    if value is None:
        return text == "—"
    return abs(float(text) - value) <= 0.05 + 1e-6


def test_figures_appear_and_match_the_server(page, station, artifacts):
    first = _wait(page, lambda s: _seq(s) >= 0 and s["lateral"] != "—", "the first figures")
    later = _wait(page, lambda s: _seq(s) > _seq(first) + 20, "updates")
    assert later["conn"] == "live"
    checked = 0
    for _ in range(5):
        s = _read(page)
        msg = station.recent(_seq(s))
        assert msg is not None, f"frame {s['seq']} not kept by the server"
        g = msg["guidance"]
        for key, name in (("lateral", "lateral_mm"), ("angle", "angle_deg"),
                          ("depth", "depth_mm"), ("remaining", "remaining_mm")):  # fmt: skip
            assert _close(s[key], g[name]), (key, s[key], g[name])
        assert s["banner"] == msg["banner"]["text"]
        assert s["step"] == msg["step"] and "navigation" in s["step"]
        assert s["zone"] == (msg["zone"] or "—")
        shown = {m["role"]: m["status"] for m in s["markers"]}
        assert shown == {m["role"]: m["status"] for m in msg["markers"]}
        checked += 1
        time.sleep(0.3)
    assert checked == 5
    page.save_screenshot(str(artifacts / "station.png"))


def _pm(text: str) -> float:
    assert text.startswith("± "), text
    return float(text[2:])


def test_uncertainty_is_shown_as_the_server_sends_it(page, station, artifacts):
    """The ± on lateral / depth / remaining are the frame's 95 % bounds (2 decimals), and
    the target view draws the lateral ellipse with the frame's semi-axes."""
    checked = 0
    t_end = time.monotonic() + WAIT
    while checked < 5 and time.monotonic() < t_end:
        s = _read(page)
        msg = station.recent(_seq(s))
        if msg is None or not msg["guidance"]["valid"] or msg["uncertainty"] is None:
            time.sleep(0.2)
            continue
        u = msg["uncertainty"]
        assert 0.0 < u["lateral_95_mm"] < 5.0 and 0.0 < u["depth_95_mm"] < 5.0, u
        assert abs(_pm(s["lateral_pm"]) - u["lateral_95_mm"]) <= 0.005 + 1e-9, (s, u)
        assert abs(_pm(s["depth_pm"]) - u["depth_95_mm"]) <= 0.005 + 1e-9, (s, u)
        assert abs(_pm(s["remaining_pm"]) - u["depth_95_mm"]) <= 0.005 + 1e-9, (s, u)
        tip = msg["guidance"]["tip_path_mm"]
        if math.hypot(tip[0], tip[1]) < 3.0:  # inside the rings: the ellipse is drawn
            e = s["ellipse"]
            px = 95.0 / 3.0  # the bullseye's scale [px/mm]
            assert e["vis"] == "visible"
            assert e["rx"] == pytest.approx(u["ellipse_mm"][0] * px, rel=1e-6)
            assert e["ry"] == pytest.approx(u["ellipse_mm"][1] * px, rel=1e-6)
        checked += 1
        time.sleep(0.3)
    assert checked == 5, "no five frames with valid guidance and an uncertainty"
    page.save_screenshot(str(artifacts / "station-uncertainty.png"))


def test_marker_status_is_shown(page):
    s = _wait(page, lambda s: len(s["markers"]) == 2, "two marker rows")
    assert {m["role"] for m in s["markers"]} == {"tool", "patient"}
    assert all(m["status"] in {"ok", "partial", "missing", "ambiguous", "monocular"}
               for m in s["markers"])  # fmt: skip


# The views are two canvases: #views-still holds the static scene (CT slices, grids, bone
# surface), drawn by WebGL off-screen once per scene and copied there; #views (WebGL, transparent)
# is redrawn with what moves -- the drill and, over it, the plan.  Pixels counted: lit (r+g+b >
# 60) on the still picture, and on the moving layer drawn (alpha > 0) and the drill's own colour.
LAYERS = """
const src = document.getElementById('views-still');
const c = document.createElement('canvas'); c.width = src.width; c.height = src.height;
const x = c.getContext('2d'); x.drawImage(src, 0, 0);
const d = x.getImageData(0, 0, c.width, c.height).data;
let still = 0; for (let i = 0; i < d.length; i += 4) if (d[i] + d[i+1] + d[i+2] > 60) still++;
const p = window.dentnavStation.views.pixels();
let moving = 0, drill = 0;
if (p) for (let i = 0; i < p.length; i += 4) {
  if (p[i+3] > 0) moving++;
  if (p[i+3] > 0 && p[i+2] > p[i+1] && p[i+2] > 1.5 * p[i]) drill++;  // the drill's blue
}
return {still, moving, drill, drawn: window.dentnavStation.views.state.drawn,
        canvas: [src.width, src.height]};
"""


def test_webgl2_context_and_a_drawn_canvas(page):
    s = _wait(page, lambda s: s["webgl"] != "WebGL2: starting", "the views to start")
    assert s["webgl"].startswith("WebGL2: ok"), s["webgl"]
    assert page.execute_script(
        "return window.dentnavStation.views.gl instanceof WebGL2RenderingContext"
    )
    t_end = time.monotonic() + WAIT
    got: dict = {}
    while time.monotonic() < t_end:
        got = page.execute_script(LAYERS)
        if got["still"] > 5000 and got["moving"] > 500 and got["drill"] > 50:
            break
        time.sleep(0.5)
    assert got["still"] > 5000, f"only {got['still']} lit pixels on the still views: {got}"
    assert got["moving"] > 500, f"the moving layer (drill, plan) barely drawn: {got}"
    assert got["drill"] > 50, f"no drill on the moving layer: {got}"
    assert got["drawn"] > 0 and got["canvas"] == [720, 540]


def test_two_clients_at_once(page, station, browser_paths):
    second = _driver(browser_paths)
    try:
        host, port = station.address
        second.get(f"http://{host}:{port}/")
        a = _wait(second, lambda s: _seq(s) >= 0, "the second client's first frame")
        _wait(second, lambda s: _seq(s) > _seq(a) + 10, "the second client's updates")
        b = _read(page)
        _wait(page, lambda s: _seq(s) > _seq(b) + 10, "the first client still updating")
        assert station.clients >= 2
    finally:
        second.quit()


def test_reconnects_after_a_server_side_drop(page, station):
    before = _wait(page, lambda s: s["conn"] == "live" and _seq(s) >= 0, "a live link")
    n0 = int(before["reconnects"])
    station.drop_clients()
    after = _wait(page, lambda s: int(s["reconnects"]) > n0, "the page to notice the drop")
    s = _wait(page, lambda s: s["conn"] == "live" and _seq(s) > _seq(after) + 10,
              "frames after reconnecting")  # fmt: skip
    assert s["lateral"] != "" and station.clients >= 1


def test_a_hidden_marker_turns_stale(browser_paths, artifacts):
    srv = _server(occlusions=((4.0, 1e9, "tool"),))  # the handpiece's LEDs hidden from 4 s on
    d = _driver(browser_paths)
    try:
        host, port = srv.address
        d.get(f"http://{host}:{port}/")

        def tool(s):
            return next((m for m in s["markers"] if m["role"] == "tool"), None)

        s = _wait(d, lambda s: tool(s) is not None and tool(s)["stale"] == "STALE",
                  "the tool flagged stale")  # fmt: skip
        assert tool(s)["status"] == "missing"
        assert tool(s)["age"].endswith(" ms")  # seen before the occlusion: how long ago
        assert s["banner"] == "TRACKING LOST"
        assert s["lateral"] == "—"
        d.save_screenshot(str(artifacts / "station-tool-hidden.png"))
    finally:
        d.quit()
        srv.close()


class _Finite:
    """Frames at 50 Hz of source time until ``stop`` is set, then ``n`` more and the end (the
    loop stops while the server keeps serving)."""

    def __init__(self, n: int) -> None:
        self.n, self.k, self.left = n, 0, n
        self.stop = threading.Event()

    def read(self):
        from navigation.markers.pose import MarkerPose
        from navigation.tracking.pose_source import PoseFrame

        if self.stop.is_set():
            if self.left <= 0:
                return None
            self.left -= 1
        self.k += 1
        t = self.k / 50.0
        return PoseFrame(t, {"T": MarkerPose.missing("T", t)}, self.k)

    def close(self) -> None:
        pass


def test_a_silent_link_says_no_data(browser_paths):
    from navigation.station.server import StationServer
    from navigation.station.state import StationState

    feed = _Finite(25)
    srv = StationServer(StationState({"tool": "T", "patient": "L"}), feed, None, port=0)
    srv.start()
    d = _driver(browser_paths)
    try:
        host, port = srv.address
        d.get(f"http://{host}:{port}/")
        _wait(d, lambda s: _seq(s) >= 0, "a first frame")
        feed.stop.set()
        assert srv.wait(WAIT)  # the loop has ended; the WebSocket stays open
        s = _wait(d, lambda s: s["banner"] == "NO DATA", "the no-data warning")
        assert s["conn"] == "no data" and srv.clients == 1
    finally:
        d.quit()
        srv.close()
