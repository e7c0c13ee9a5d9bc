"""Update rate of the navigation station as its clients receive it (JSON).

Starts ``dentnav navigate`` (the simulated freehand session, tracker on every rendered stereo
frame at 48 Hz) in a subprocess on a free loopback port, connects ``--clients`` WebSocket
clients (aiohttp, each acknowledging every frame as the page does) and optionally one headless
Chromium page (``--browser``, at the same time, WebGL2 through SwiftShader), warms up, then
counts over ``--seconds`` (10 s):

- ``clients[i].fps``: frames received per second by each client;
- ``clients[i].skipped``: frames of the loop the client did not get (dropped for it);
- ``clients[i].latency_ms_p50`` / ``_p95``: from the server's ``sent_unix_ms`` stamp to the
  client's receipt and parse (one machine, one clock);
- ``browser.fps``: frames the page handled per second (``window.dentnavStation.frames``);
- ``loop_hz``: the server's tracking-loop rate, from the frame sequence numbers over the same
  window (``loop_hz_reported``: the median of the rate the server puts in its frames).

Usage: ``python benchmarks/bench_station.py [--seconds 10] [--clients 2] [--browser]``
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import shutil
import socket
import statistics
import subprocess
import sys
import time
from typing import Any

import aiohttp


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def _wait_up(url: str, timeout: float = 120.0) -> None:
    t_end = time.monotonic() + timeout
    async with aiohttp.ClientSession() as s:
        while time.monotonic() < t_end:
            try:
                async with s.get(url) as r:
                    if r.status == 200:
                        return
            except aiohttp.ClientError:
                pass
            await asyncio.sleep(0.2)
    raise RuntimeError(f"station not up at {url}")


async def _client(url: str, t_start: float, t_stop: float) -> dict[str, Any]:
    seqs: list[int] = []
    lat: list[float] = []
    hz: list[float] = []
    async with aiohttp.ClientSession() as s, s.ws_connect(url, max_msg_size=0) as ws:
        async for msg in ws:
            m = json.loads(msg.data)
            now = time.time()
            if m["type"] != "frame":
                continue
            await ws.send_str(json.dumps({"type": "ack", "seq": m["seq"]}))
            if now < t_start:
                continue
            if now >= t_stop:
                break
            seqs.append(m["seq"])
            lat.append(now * 1000.0 - m["sent_unix_ms"])
            if m["loop_hz"] is not None:
                hz.append(m["loop_hz"])
    span = t_stop - t_start
    q = statistics.quantiles(lat, n=20) if len(lat) >= 20 else [float("nan")] * 19
    return {
        "frames": len(seqs),
        "fps": len(seqs) / span,
        "skipped": (seqs[-1] - seqs[0] + 1 - len(seqs)) if seqs else None,
        "latency_ms_p50": statistics.median(lat) if lat else None,
        "latency_ms_p95": q[18],
        "_seq": (seqs[0], seqs[-1]) if seqs else None,
        "_hz": statistics.median(hz) if hz else None,
    }


def _browser(url: str, warmup: float, seconds: float) -> dict[str, Any] | None:
    chrome, driver = shutil.which("chromium"), shutil.which("chromedriver")
    if not (chrome and driver):
        return None
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = chrome
    for flag in ("--headless=new", "--no-sandbox", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader", "--window-size=1400,900"):  # fmt: skip
        opts.add_argument(flag)
    d = webdriver.Chrome(service=Service(driver), options=opts)
    try:
        d.get(url)
        time.sleep(warmup + 3.0)
        n0, t0 = d.execute_script("return window.dentnavStation.frames"), time.monotonic()
        time.sleep(seconds)
        n1, t1 = d.execute_script("return window.dentnavStation.frames"), time.monotonic()
        webgl = d.execute_script("return document.getElementById('webgl').textContent")
        return {"fps": (n1 - n0) / (t1 - t0), "webgl": webgl}
    finally:
        d.quit()


async def _measure(
    port: int, n_clients: int, warmup: float, seconds: float, browser: bool
) -> tuple[list[dict], dict | None]:
    """The WebSocket clients and (in a thread, at the same time) the browser page."""
    page = (
        asyncio.to_thread(_browser, f"http://127.0.0.1:{port}/", 0.0, seconds)
        if browser
        else asyncio.sleep(0, None)
    )
    t_start = time.time() + warmup + (3.0 if browser else 0.0)
    res = await asyncio.gather(
        page, *(_client(f"ws://127.0.0.1:{port}/ws", t_start, t_start + seconds)
                for _ in range(n_clients))
    )  # fmt: skip
    return list(res[1:]), res[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--warmup", type=float, default=3.0)
    ap.add_argument("--clients", type=int, default=2)
    ap.add_argument("--browser", action="store_true", help="also one headless Chromium page")
    args = ap.parse_args()
    port = _free_port()
    total = args.warmup + args.seconds + 20
    cmd = [sys.executable, "-m", "dentnav", "navigate", "--port", str(port),
           "--duration", str(total + 30)]  # fmt: skip
    proc = subprocess.Popen(cmd, stderr=subprocess.DEVNULL, env=dict(os.environ))
    try:
        asyncio.run(_wait_up(f"http://127.0.0.1:{port}/"))
        clients, browser = asyncio.run(
            _measure(port, args.clients, args.warmup, args.seconds, args.browser)
        )
    finally:
        proc.terminate()
        proc.wait(30)
    spans = [c["_seq"] for c in clients if c["_seq"]]
    loop_hz = (
        statistics.median((b - a) / args.seconds for a, b in spans) if spans else None
    )  # seq advance over the window = frames tracked
    out = {
        "seconds": args.seconds,
        "camera_hz": 48.0,
        "loop_hz": loop_hz,
        "loop_hz_reported": statistics.median(c["_hz"] for c in clients if c["_hz"]),
        "clients": [{k: v for k, v in c.items() if not k.startswith("_")} for c in clients],
        "browser": browser,
        "cpus": os.cpu_count(),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
