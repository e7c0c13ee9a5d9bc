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
   WebSocket with acknowledgement flow control, each frame sent at its exposure +
   ``--send-delay-ms``, :mod:`navigation.station.pacing`) to ``--clients`` headless Chromium
   pages (each its own browser, WebGL2 through SwiftShader).  A frame exposed while the tracking
   thread was busy is handed to it when it asks, late (the camera's newest-frame buffer,
   :data:`dentnav.cli._bench_replay.NEWEST_FRAME_BUFFER`: its lateness counts in the
   latency); one overwritten by a newer exposure before that is lost (``source_skipped``).
3. **In each page** (``static/station.js``) the first ``requestAnimationFrame`` after a
   frame's DOM update (the rendering step that paints it, after the views' WebGL draw) takes
   ``performance.timeOrigin + performance.now()``; minus the frame's exposure stamp, that is
   its latency, after taking off the page's measured clock offset.  Both are this machine's
   system clock (``clock_offset_ms``: the page's
   clock minus Python's, measured through selenium, with its uncertainty).  Frames painted
   in the same animation frame count once (the newest is what is displayed).  The window is
   the camera frames *exposed* in it, a whole number of periods
   (:mod:`dentnav.cli._bench_frames`: a stream that paints every frame reads exactly
   ``--rate``), and each frame not displayed is given its cause.

JSON keys: ``fps_displayed`` (per client: the window's camera frames it displayed — each
the newest of an animation frame — per second of the window; the key is the lowest client's,
``fps_displayed_clients`` lists them), ``latency_ms_p50`` / ``latency_ms_p95`` (all clients'
displayed frames), ``dropped_frames`` (camera frames of the window not displayed, summed over
clients), ``drop_causes`` (per client: ``skipped_at_source`` — the tracking thread was late
for its period, ``not_received`` — replaced in the server's slot, ``coalesced`` — received but
a newer one came before the next animation frame, ``not_painted``), ``arrival_ms`` (per
client: exposure → the page's handler p50 / p95 / std, and ``gaps_under_vsync``: consecutive
frames arriving less than 16.7 ms apart), ``send_delay_ms`` (the pacing; ``None`` with
``--no-pacing``) and ``sends`` (the window's frames ready for their slot, ``paced``, or after
it, ``late``, and of them ``spaced``: held to keep one refresh after the frame before), ``ready_ms_p50`` / ``_p95`` / ``_p99`` (exposure → the frame's message handed to the
event loop: decode, tracking, guidance and its uncertainty, JSON), ``source_skipped``
(periods the tracking thread missed), ``server_replaced`` (frames replaced in a slow client's
slot), ``clients``, ``seconds`` (the window: its camera periods × the period), ``rate_hz``,
``loop_hz`` (frames tracked per second), ``track_ms_p50`` / ``track_ms_p95`` (decode + track
per frame, wall),
``cpu_ms_per_frame`` (CPU time per frame of the server process — tracking, guidance,
WebSocket — per frame tracked, and of each browser's process tree per frame displayed) and
``cpu_cores_used`` (the same over the window, in cores: what the pipeline takes, however
loaded the machine; ``browser_processes``: all browsers' by Chromium process type), ``load`` (``load_avg_1m`` before / after, ``cpus``), ``clock``, ``clock_offset_ms``,
``views`` and ``views_fps`` (the WebGL views' draws per second per client; ``--views-hz``
caps them, ``--no-views`` leaves them out: the figures, target and gauge still update at
every frame), ``views_cpu_ms_per_draw`` (per client, what one draw of the views costs: its
``page`` main-thread time — three.js and the GL calls, wall — and the CPU of the GPU
process's GL command decoder, ``gpu_main``, and of SwiftShader's rasteriser threads,
``swiftshader``), ``cpu_ms_per_frame_threads`` (all browsers' CPU per frame displayed, by
process and part: ``renderer:main`` JavaScript, style, layout, paint; ``renderer:compositor``,
``renderer:raster-workers``; ``gpu-process:display-compositor`` the software compositing of
the page; ``gpu-process:main``, ``gpu-process:swiftshader`` WebGL), ``targets`` and
``meets_targets`` (``fps_displayed`` ≥ 48, p95 ≤ 30 ms).  The browser side is
:mod:`dentnav.cli._bench_browser`, the camera side :mod:`dentnav.cli._bench_replay`.
Needs the station extra (aiohttp), selenium and Debian's ``chromium`` + ``chromium-driver``.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

from dentnav.cli._bench_browser import (
    FLAGS,
    clock_offset,
    cpu_seconds,
    delta,
    driver,
    pct,
    views_drawn,
)
from dentnav.cli._bench_frames import Periods, client_frames
from dentnav.cli._bench_replay import ReplayCamera, make_recording
from dentnav.cli._io import emit_json
from navigation.station.pacing import MAX_SEND_DELAY, SEND_DELAY
from planning.errors import DentnavError, InputError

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
    parser.add_argument(
        "--send-delay-ms", type=float, default=SEND_DELAY * 1e3,
        help="the station's de-jitter delay: each frame sent at exposure + this [ms] "
        f"(default {SEND_DELAY * 1e3:g}, navigation.station.pacing.SEND_DELAY)",
    )  # fmt: skip
    parser.add_argument(
        "--no-pacing", action="store_true", help="send each frame when ready (no de-jitter)"
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def _check(args: argparse.Namespace) -> tuple[str, str]:
    if not 1 <= args.clients <= 8:
        raise InputError(field="--clients", value=args.clients, expected="1–8")
    for name in ("seconds", "warmup", "rate"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise InputError(field=f"--{name}", value=v, expected="a positive number")
    if args.seconds < 2.0 / args.rate:
        raise InputError(
            field="--seconds",
            value=args.seconds,
            expected=f"at least two camera periods (≥ {2.0 / args.rate:.3g} s at --rate {args.rate:g})",
        )
    if not (math.isfinite(args.views_hz) and args.views_hz >= 0):
        raise InputError(field="--views-hz", value=args.views_hz, expected="≥ 0 (0: every frame)")
    if not (math.isfinite(args.send_delay_ms) and 0 <= args.send_delay_ms <= MAX_SEND_DELAY * 1e3):
        raise InputError(
            field="--send-delay-ms",
            value=args.send_delay_ms,
            expected=f"0–{MAX_SEND_DELAY * 1e3:g}",
        )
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


def _query(args: argparse.Namespace) -> str:
    if args.no_views:
        return "?views=0"
    return f"?views_hz={args.views_hz:g}" if args.views_hz > 0 else ""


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
        delay = None if args.no_pacing else args.send_delay_ms * 1e-3
        srv = StationServer(StationState(roles, nav), camera, scene, port=0, paced=False,
                            source_name="replay (bench)", send_delay=delay)  # fmt: skip
        drivers: list[Any] = []
        try:
            host, port = srv.start()
            for _ in range(args.clients):
                d = driver(paths, tuple(args.browser_flag))
                d.get(f"http://{host}:{port}/{_query(args)}")
                drivers.append(d)
            time.sleep(args.warmup)
            offsets = [clock_offset(d) for d in drivers]
            t_a = time.time() * 1e3
            st0 = (srv.stats.frames, srv.stats.dropped, camera.skipped, len(camera.track_ms),
                   srv.pacer.stats.paced, srv.pacer.stats.late, srv.pacer.stats.spaced)  # fmt: skip
            pids = [d.service.process.pid for d in drivers]
            cpu0 = [time.process_time(), *(cpu_seconds(p) for p in pids)]
            th0 = [cpu_seconds(p, threads=True) for p in pids]
            drawn0 = [views_drawn(d) for d in drivers]
            time.sleep(args.seconds)
            cpu1 = [time.process_time(), *(cpu_seconds(p) for p in pids)]
            th1 = [cpu_seconds(p, threads=True) for p in pids]
            drawn1 = [views_drawn(d) for d in drivers]
            t_b = time.time() * 1e3
            st1 = (srv.stats.frames, srv.stats.dropped, camera.skipped, len(camera.track_ms),
                   srv.pacer.stats.paced, srv.pacer.stats.late, srv.pacer.stats.spaced)  # fmt: skip
            time.sleep(0.3)  # the window's last paints
            js = "const s = window.dentnavStation; return [s.painted, s.received]"
            painted, received = zip(*(d.execute_script(js) for d in drivers))
            webgl = drivers[0].execute_script("return document.getElementById('webgl').textContent")
        finally:
            for d in drivers:
                d.quit()
            camera.stop.set()
            srv.close()
    periods = Periods(camera.t0, camera.period)
    window = periods.window(t_a / 1e3, t_b / 1e3)  # the camera frames exposed in the window
    span = len(window) * camera.period
    wall = (t_b - t_a) / 1e3  # what the counters and CPU times were sampled over
    tracked = {periods.of(e * 1e3) for e in camera.exposures}
    frames = [
        client_frames(p, r, periods, window, tracked, o)
        for p, r, (o, _) in zip(painted, received, offsets)
    ]
    shown = [list(f["shown"].values()) for f in frames]
    fps = [len(s) / span for s in shown]
    lat = [x for s in shown for x, _ in s]
    dropped = [len(window) - len(s) for s in shown]
    track = camera.track_ms[st0[3] : st1[3]]
    ready = camera.ready_ms[st0[3] : st1[3]]
    out = {
        "fps_displayed": min(fps) if fps else None,
        "fps_displayed_clients": fps,
        "latency_ms_p50": pct(lat, 50),
        "latency_ms_p95": pct(lat, 95),
        "latency_ms_min": min(lat) if lat else None,
        "dropped_frames": sum(dropped),
        "dropped_frames_clients": dropped,
        "drop_causes": [f["drop_causes"] for f in frames],
        "arrival_ms": [f["arrival_ms"] for f in frames],
        "send_delay_ms": None if delay is None else args.send_delay_ms,
        "sends": {"paced": st1[4] - st0[4], "late": st1[5] - st0[5], "spaced": st1[6] - st0[6]},
        "ready_ms_p50": pct(ready, 50),
        "ready_ms_p95": pct(ready, 95),
        "ready_ms_p99": pct(ready, 99),
        "source_skipped": st1[2] - st0[2],
        "server_replaced": st1[1] - st0[1],
        "clients": args.clients,
        "seconds": span,
        "rate_hz": args.rate,
        "loop_hz": (st1[0] - st0[0]) / wall,
        "cpu_ms_per_frame": {
            "server": (cpu1[0] - cpu0[0]) * 1e3 / max(1, st1[0] - st0[0]),
            "browsers": [
                delta(a, b) * 1e3 / max(1, len(s)) for a, b, s in zip(cpu0[1:], cpu1[1:], shown)
            ],
        },
        "cpu_cores_used": {
            "server": (cpu1[0] - cpu0[0]) / wall,
            "browsers": [delta(a, b) / wall for a, b in zip(cpu0[1:], cpu1[1:])],
            "browser_processes": {
                k: sum(b.get(k, 0.0) - a.get(k, 0.0) for a, b in zip(cpu0[1:], cpu1[1:])) / wall
                for k in sorted({k for b in cpu1[1:] for k in b})
            },
        },
        "cpu_ms_per_frame_threads": _per_frame(th0, th1, sum(len(s) for s in shown)),
        "track_ms_p50": pct(track, 50),
        "track_ms_p95": pct(track, 95),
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
        "views_fps": [(b[0] - a[0]) / wall for a, b in zip(drawn0, drawn1)],
        "views_cpu_ms_per_draw": [
            _per_draw(a, b, t0, t1) for a, b, t0, t1 in zip(drawn0, drawn1, th0, th1)
        ],
        "browser_flags": [*FLAGS, *args.browser_flag],
        "targets": TARGETS,
    }
    out["meets_targets"] = bool(
        out["fps_displayed"] is not None and out["fps_displayed"] >= TARGETS["fps_displayed"]
        and out["latency_ms_p95"] is not None
        and out["latency_ms_p95"] <= TARGETS["latency_ms_p95"]
    )  # fmt: skip
    return out


def _per_frame(
    th0: list[dict[str, float]], th1: list[dict[str, float]], frames: int
) -> dict[str, float]:
    """All browsers' CPU [ms] per frame displayed, by ``<process>:<part>`` (≥ 0.05 ms)."""
    out: dict[str, float] = {}
    for a, b in zip(th0, th1):
        for k, v in b.items():
            out[k] = out.get(k, 0.0) + (v - a.get(k, 0.0)) * 1e3 / max(1, frames)
    return {k: round(v, 2) for k, v in sorted(out.items(), key=lambda kv: -kv[1]) if v >= 0.05}


def _per_draw(
    a: tuple[int, float], b: tuple[int, float], t0: dict[str, float], t1: dict[str, float]
) -> dict[str, float] | None:
    """One page's cost of one draw of the views [ms] (None without draws)."""
    n = b[0] - a[0]
    if n <= 0:
        return None

    def cpu(key: str) -> float:
        return round((t1.get(key, 0.0) - t0.get(key, 0.0)) * 1e3 / n, 3)

    return {
        "page": round((b[1] - a[1]) / n, 3),
        "gpu_main": cpu("gpu-process:main"),
        "swiftshader": cpu("gpu-process:swiftshader"),
    }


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
