"""``dentnav bench navigate --json``: the live station's speed, camera exposure → painted in a browser.

1. **A recording** of real-size stereo pairs (640×480) is made once, at start, into a
   temporary directory: ``--frames`` pairs (default 240, 5 s at 48 Hz) of the simulated
   freehand session rendered and written as ``dentnav serve --record`` writes them
   (:class:`~navigation.tracking.recording.Recorder`, ``spots`` codec, exact for the
   tracker), with the simulated calibration (pivots, PLM1..3, registration) for the chain.
2. **The live pipeline** replays it with no simulation rendering in the loop: a camera
   schedule at ``--rate`` (48 Hz) releases one recorded pair per period (looping over the
   recording), stamped with its **exposure** time (``time.time()`` when its period starts);
   the pair is decoded, tracked (:class:`~navigation.tracking.tracker.Tracker`), run through
   the guidance and its uncertainty (:class:`~navigation.guidance.navigator.Navigator`) and
   the station (:class:`~navigation.station.server.StationServer`: banner, markers,
   WebSocket with acknowledgement flow control) to ``--clients`` headless Chromium pages
   (each its own browser, WebGL2 through SwiftShader).  A period the tracking thread is too
   late for is skipped, as a camera's frame is lost when the host does not take it
   (``source_skipped``).
3. **In each page** (``static/station.js``) the first ``requestAnimationFrame`` after a
   frame's DOM update (the rendering step that paints it, after the views' WebGL draw) takes
   ``performance.timeOrigin + performance.now()``; minus the frame's exposure stamp, that is
   its latency, after taking off the page's measured clock offset.  Both are this machine's
   system clock (``clock_offset_ms``: the page's
   clock minus Python's, measured through selenium, with its uncertainty).  Frames painted
   in the same animation frame count once (the newest is what is displayed).

JSON keys: ``fps_displayed`` (per client: animation frames that showed a new camera frame,
per second; the key is the lowest client's, ``fps_displayed_clients`` lists them),
``latency_ms_p50`` / ``latency_ms_p95`` (all clients' displayed frames), ``dropped_frames``
(camera frames of the window not displayed, summed over clients; ``source_skipped``:
periods the tracking thread missed; ``server_replaced``: frames replaced in a slow client's
slot), ``clients``, ``seconds``, ``rate_hz``, ``loop_hz`` (frames tracked per second),
``track_ms_p50`` / ``track_ms_p95`` (decode + track + guidance per frame, wall),
``cpu_ms_per_frame`` (CPU time per frame of the server process — tracking, guidance,
WebSocket — per frame tracked, and of each browser's process tree per frame displayed) and
``cpu_cores_used`` (the same over the window, in cores: what the pipeline takes, however
loaded the machine; ``browser_processes``: all browsers' by Chromium process type), ``load`` (``load_avg_1m`` before / after, ``cpus``), ``clock``, ``clock_offset_ms``,
``views`` and ``views_fps`` (the WebGL views' draws per second per client; ``--views-hz``
caps them, ``--no-views`` leaves them out: the figures, target and gauge still update at
every frame), ``targets`` and ``meets_targets`` (``fps_displayed`` ≥ 48, p95 ≤ 30 ms).
Needs the station extra (aiohttp), selenium and Debian's ``chromium`` + ``chromium-driver``.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from dentnav.cli._io import emit_json
from planning.errors import DentnavError, InputError

#: Chromium as the browser tests run it, plus software compositing: without a GPU, compositing
#: the page through SwiftShader's GL took ≈ 0.4 cores at 10 fps (the renderer 0.06); WebGL2
#: (the views) still goes through SwiftShader.
FLAGS = ("--headless=new", "--no-sandbox", "--use-angle=swiftshader",
         "--enable-unsafe-swiftshader", "--window-size=1400,900", "--disable-dev-shm-usage",
         "--disable-gpu-compositing")  # fmt: skip
TARGETS = {"fps_displayed": 48.0, "latency_ms_p95": 30.0}
CLOCK = (
    "exposure: the server's time.time() when the frame's camera period starts (before "
    "decode and tracking); painted: the page's performance.timeOrigin + performance.now() "
    "in the first requestAnimationFrame after the frame's DOM update; both this machine's "
    "system clock"
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--clients", type=int, default=2, help="browser pages (default 2)")
    parser.add_argument("--seconds", type=float, default=10.0, help="measured window [s]")
    parser.add_argument("--warmup", type=float, default=4.0, help="before the window [s]")
    parser.add_argument("--frames", type=int, default=240, help="recorded pairs (looped)")
    parser.add_argument("--rate", type=float, default=48.0, help="camera rate [Hz]")
    parser.add_argument("--seed", type=int, default=0, help="sim seed of the recording")
    parser.add_argument(
        "--no-views", action="store_true", help="pages without the WebGL views (?views=0)"
    )
    parser.add_argument(
        "--views-hz", type=float, default=0.0,
        help="draw the WebGL views at most this often (?views_hz=; 0: every frame)",
    )  # fmt: skip
    parser.add_argument(
        "--browser-flag", action="append", default=[], metavar="FLAG",
        help="extra Chromium flag (repeatable), e.g. --browser-flag=--disable-gpu-compositing",
    )  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def _check(args: argparse.Namespace) -> tuple[str, str]:
    if not 1 <= args.clients <= 8:
        raise InputError(field="--clients", value=args.clients, expected="1–8")
    for name in ("seconds", "warmup", "rate"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise InputError(field=f"--{name}", value=v, expected="a positive number")
    if not (math.isfinite(args.views_hz) and args.views_hz >= 0):
        raise InputError(field="--views-hz", value=args.views_hz, expected="≥ 0 (0: every frame)")
    if not 10 <= args.frames <= 5000:
        raise InputError(field="--frames", value=args.frames, expected="10–5000")
    chrome = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    try:
        import aiohttp  # noqa: F401
        import selenium  # noqa: F401
    except ImportError as exc:
        raise DentnavError(
            f"{exc.name} is not installed; install the station extra and selenium"
        ) from None
    if not (chrome and driver):
        raise DentnavError("chromium and chromedriver are needed (Debian: chromium-driver)")
    return chrome, driver


def make_recording(path: Path, frames: int, rate: float, seed: int) -> tuple[Any, Any, Any]:
    """Record ``frames`` rendered pairs of the simulated freehand session to ``path``;
    returns (world, calibrated chain, calibration) for the replay's tracker and guidance."""
    import numpy as np

    from dentnav.cli.navigate import FreehandLiveSource
    from navigation.guidance.chain import TransformChain
    from navigation.sim.calibration import calibrate
    from navigation.sim.world import SimWorld
    from navigation.tracking.recording import Recorder

    world = SimWorld.default(seed=seed)
    cal = calibrate(world, np.random.default_rng([seed, 0xCA1]))
    imp = world.implant
    chain = TransformChain(imp.T_ct_path, cal.T_ct_patient, cal.T_tool_tip)
    src = FreehandLiveSource(world, fps=rate, seed=seed, chain=chain)
    info = {"source": "sim freehand (dentnav bench navigate)", "rate_hz": rate}
    with Recorder(path, frames=True, info=info) as rec:
        for _ in range(frames):
            pf = src.read()
            while not rec.record(pf.timestamp, pf.poses, frame=src.last_frame, index=pf.index):
                time.sleep(0.01)  # the writer's queue is full: wait (not timed)
    return world, chain, cal


class ReplayCamera:
    """The recorded pairs at a camera's pace (module docstring, step 2): one per period of
    the wall clock, looping; each tracked and returned as a pose frame whose ``extra`` holds
    its exposure stamp.  A frame source for :class:`~navigation.station.server.StationServer`
    with ``paced=False``."""

    def __init__(self, path: Path, tracker: Any, rate: float) -> None:
        from navigation.tracking.replay import RecordingFrameSource

        self.path, self.tracker, self.period = path, tracker, 1.0 / rate
        self._open = RecordingFrameSource
        self.frames = RecordingFrameSource(path)
        self.t0: float | None = None
        self.k = -1
        self.skipped = 0
        self.track_ms: list[float] = []
        self.exposures: list[float] = []
        self.stop = threading.Event()

    def _next_pair(self) -> Any:
        fr = self.frames.read()
        if fr is None:  # loop the recording
            self.frames.close()
            self.frames = self._open(self.path)
            fr = self.frames.read()
        return fr

    def read(self) -> Any:
        import dataclasses

        from navigation.tracking.pose_source import PoseFrame

        if self.stop.is_set():
            return None
        now = time.time()
        if self.t0 is None:
            self.t0 = now
        k = max(self.k + 1, math.ceil((now - self.t0) / self.period))
        if k > self.k + 1:  # periods gone by while the last frame was processed: lost
            self.skipped += k - self.k - 1
        self.k = k
        exposure = self.t0 + k * self.period
        delay = exposure - time.time()
        if delay > 0 and self.stop.wait(delay):
            return None
        w0 = time.perf_counter()
        pair = dataclasses.replace(self._next_pair(), timestamp=k * self.period, index=k)
        res = self.tracker.process(pair)
        self.track_ms.append((time.perf_counter() - w0) * 1e3)
        self.exposures.append(exposure)
        return PoseFrame(k * self.period, res.markers, k, None,
                         {"step": "bench: replayed recording", "exposure_unix_ms": exposure * 1e3})  # fmt: skip

    def close(self) -> None:
        self.frames.close()


def _driver(paths: tuple[str, str], extra: tuple[str, ...] = ()) -> Any:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = paths[0]
    for flag in (*FLAGS, *extra):
        opts.add_argument(flag)
    d = webdriver.Chrome(service=Service(paths[1]), options=opts)
    d.set_page_load_timeout(120)
    d.set_script_timeout(120)
    return d


def _drawn(d: Any) -> int:
    """The page's WebGL view draws so far (0 without views)."""
    js = "const v = window.dentnavStation.views; return v ? v.state.drawn : 0"
    return int(d.execute_script(js))


def _query(args: argparse.Namespace) -> str:
    if args.no_views:
        return "?views=0"
    return f"?views_hz={args.views_hz:g}" if args.views_hz > 0 else ""


def _clock_offset(d: Any) -> tuple[float, float]:
    """(page clock − Python clock, ± half the round trip) [ms], best of 5."""
    best = (math.inf, math.inf)
    for _ in range(5):
        a = time.time()
        js = float(d.execute_script("return performance.timeOrigin + performance.now()"))
        b = time.time()
        half = (b - a) * 500.0
        if half < best[1]:
            best = (js - (a + b) * 500.0, half)
    return best


def _cpu_seconds(pid: int) -> dict[str, float]:
    """CPU time [s] (user + system) of process ``pid`` and its descendants by Chromium
    process type (``renderer``, ``gpu-process``, ... ``browser`` for the rest; Linux
    ``/proc``, 0 where unreadable)."""
    tick = os.sysconf("SC_CLK_TCK")
    stats: dict[int, tuple[int, float]] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            f = (d / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        stats[int(d.name)] = (int(f[1]), (int(f[11]) + int(f[12])) / tick)
    out: dict[str, float] = {}
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            cmd = Path(f"/proc/{p}/cmdline").read_bytes().replace(b"\0", b" ").split()
        except OSError:  # (Chromium rewrites its children's argv as one string)
            cmd = []
        kind = next((c[7:].decode() for c in cmd if c.startswith(b"--type=")), "browser")
        out[kind] = out.get(kind, 0.0) + stats.get(p, (0, 0.0))[1]
        todo.extend(c for c, (pp, _) in stats.items() if pp == p)
    return out


def _delta(a: dict[str, float], b: dict[str, float]) -> float:
    return sum(b.values()) - sum(a.values())


def _pct(v: list[float], q: float) -> float | None:
    if not v:
        return None
    s = sorted(v)
    return float(s[min(len(s) - 1, max(0, math.ceil(q / 100.0 * len(s)) - 1))])


def _displayed(
    painted: list[list[float]], t_a: float, t_b: float, offset: float = 0.0
) -> list[tuple[int, float]]:
    """(seq, latency) of the frames displayed in [t_a, t_b] [unix ms, Python's clock]: per
    animation frame (same rAF timestamp) the newest seq.  ``offset`` [ms]: the page's clock
    minus Python's (:func:`_clock_offset`), taken off the page's times so that exposure and
    paint are on one clock (Chromium's ``timeOrigin`` is fixed at page load, so the page's
    wall clock can drift from the system's by milliseconds)."""
    frames: dict[float, tuple[int, float]] = {}
    for seq, lat, at, ts in painted:
        at, lat = at - offset, lat - offset
        if t_a <= at <= t_b and (ts not in frames or seq > frames[ts][0]):
            frames[ts] = (int(seq), float(lat))
    return list(frames.values())


def run_bench(args: argparse.Namespace, paths: tuple[str, str]) -> dict[str, Any]:
    from navigation.guidance.navigator import Navigator, UncertaintyInputs
    from navigation.sim.freehand import FreehandConfig
    from navigation.station.scene import StationScene
    from navigation.station.server import StationServer
    from navigation.station.state import StationState

    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="dentnav-bench-navigate-") as tmp:
        path = Path(tmp) / "session.dnrec"
        world, chain, cal = make_recording(path, args.frames, args.rate, args.seed)
        tracker = world.tracker()  # the rig and the marker designs; no rendering from here on
        cfg = FreehandConfig(camera_fps=args.rate)
        inputs = UncertaintyInputs(
            cal.registration.points_ct, cal.fiducial_fle, cal.tool_tip_cov, cal.fiducial_common_ct,
            sigma_px=tracker.config.centroid_noise_px, led_tolerance=cfg.led_tolerance_spec,
        )  # fmt: skip
        imp = world.implant
        nav = Navigator(
            chain, float(imp.drill_depth), {r: world.markers[r] for r in ("patient", "tool")},
            tracker.rig, filters={"patient": cfg.patient_filter}, uncertainty=inputs,
            max_age=cfg.max_age,
        )  # fmt: skip
        roles = {r: world.marker_name(r) for r in ("tool", "patient")}
        camera = ReplayCamera(path, tracker, args.rate)
        scene = StationScene(world.phantom.volume, imp).message_body()
        srv = StationServer(StationState(roles, nav), camera, scene, port=0, paced=False,
                            source_name="replay (bench)")  # fmt: skip
        drivers: list[Any] = []
        try:
            host, port = srv.start()
            for _ in range(args.clients):
                d = _driver(paths, tuple(args.browser_flag))
                d.get(f"http://{host}:{port}/{_query(args)}")
                drivers.append(d)
            time.sleep(args.warmup)
            offsets = [_clock_offset(d) for d in drivers]
            t_a = time.time() * 1e3
            st0 = (srv.stats.frames, srv.stats.dropped, camera.skipped, len(camera.track_ms))
            pids = [d.service.process.pid for d in drivers]
            cpu0 = [time.process_time(), *(_cpu_seconds(p) for p in pids)]
            drawn0 = [_drawn(d) for d in drivers]
            time.sleep(args.seconds)
            cpu1 = [time.process_time(), *(_cpu_seconds(p) for p in pids)]
            drawn1 = [_drawn(d) for d in drivers]
            t_b = time.time() * 1e3
            st1 = (srv.stats.frames, srv.stats.dropped, camera.skipped, len(camera.track_ms))
            time.sleep(0.3)  # the window's last paints
            painted = [d.execute_script("return window.dentnavStation.painted") for d in drivers]
            webgl = drivers[0].execute_script("return document.getElementById('webgl').textContent")
        finally:
            for d in drivers:
                d.quit()
            camera.stop.set()
            srv.close()
    span = (t_b - t_a) / 1e3
    shown = [_displayed(p, t_a, t_b, o) for p, (o, _) in zip(painted, offsets)]
    fps = [len(s) / span for s in shown]
    lat = [x for s in shown for _, x in s]
    slots = args.rate * span
    dropped = [max(0, round(slots - len(s))) for s in shown]
    track = camera.track_ms[st0[3] : st1[3]]
    out = {
        "fps_displayed": min(fps) if fps else None,
        "fps_displayed_clients": fps,
        "latency_ms_p50": _pct(lat, 50),
        "latency_ms_p95": _pct(lat, 95),
        "latency_ms_min": min(lat) if lat else None,
        "dropped_frames": sum(dropped),
        "dropped_frames_clients": dropped,
        "source_skipped": st1[2] - st0[2],
        "server_replaced": st1[1] - st0[1],
        "clients": args.clients,
        "seconds": span,
        "rate_hz": args.rate,
        "loop_hz": (st1[0] - st0[0]) / span,
        "cpu_ms_per_frame": {
            "server": (cpu1[0] - cpu0[0]) * 1e3 / max(1, st1[0] - st0[0]),
            "browsers": [
                _delta(a, b) * 1e3 / max(1, len(s)) for a, b, s in zip(cpu0[1:], cpu1[1:], shown)
            ],
        },
        "cpu_cores_used": {
            "server": (cpu1[0] - cpu0[0]) / span,
            "browsers": [_delta(a, b) / span for a, b in zip(cpu0[1:], cpu1[1:])],
            "browser_processes": {
                k: sum(b.get(k, 0.0) - a.get(k, 0.0) for a, b in zip(cpu0[1:], cpu1[1:])) / span
                for k in sorted({k for b in cpu1[1:] for k in b})
            },
        },
        "track_ms_p50": _pct(track, 50),
        "track_ms_p95": _pct(track, 95),
        "recording": {"pairs": args.frames, "size": [640, 480], "codec": "spots"},
        "load": {
            "load_avg_1m_before": load0,
            "load_avg_1m_after": os.getloadavg()[0],
            "cpus": os.cpu_count(),
        },
        "clock": CLOCK,
        "clock_offset_ms": [{"offset": o, "plus_minus": e} for o, e in offsets],
        "webgl": webgl,
        "views": "off"
        if args.no_views
        else (f"≤ {args.views_hz:g} Hz" if args.views_hz else "every frame"),
        "views_fps": [(b - a) / span for a, b in zip(drawn0, drawn1)],
        "browser_flags": [*FLAGS, *args.browser_flag],
        "targets": TARGETS,
    }
    out["meets_targets"] = bool(
        out["fps_displayed"] is not None and out["fps_displayed"] >= TARGETS["fps_displayed"]
        and out["latency_ms_p95"] is not None
        and out["latency_ms_p95"] <= TARGETS["latency_ms_p95"]
    )  # fmt: skip
    return out


def run(args: argparse.Namespace) -> int:
    paths = _check(args)
    out = run_bench(args, paths)
    if args.json:
        emit_json(out)
    else:
        print(
            f"{args.clients} clients: {out['fps_displayed']:.1f} fps displayed (lowest), "
            f"exposure → painted p50 {out['latency_ms_p50']:.1f} ms, p95 "
            f"{out['latency_ms_p95']:.1f} ms; {out['dropped_frames']} frames dropped; "
            f"load {out['load']['load_avg_1m_after']:.1f} on {out['load']['cpus']} cpus"
        )
    return 0
