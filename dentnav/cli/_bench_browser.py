"""``dentnav bench navigate``, the browser side: headless Chromium pages, their clock, their CPU
time by process and thread, and the frames each displayed (:mod:`dentnav.cli.bench_navigate`,
step 3)."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any

#: Chromium as the browser tests run it, plus software compositing: without a GPU, compositing
#: the page through SwiftShader's GL took ≈ 0.4 cores at 10 fps (the renderer 0.06); WebGL2
#: (the views) still goes through SwiftShader.
FLAGS = ("--headless=new", "--no-sandbox", "--use-angle=swiftshader",
         "--enable-unsafe-swiftshader", "--window-size=1400,900", "--disable-dev-shm-usage",
         "--disable-gpu-compositing")  # fmt: skip


def driver(paths: tuple[str, str], extra: tuple[str, ...] = ()) -> Any:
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


def views_drawn(d: Any) -> tuple[int, float]:
    """The page's WebGL view draws so far and their main-thread time [ms] (0, 0 without
    views; ``static/views.js``, ``state``)."""
    js = "const v = window.dentnavStation.views; return v ? [v.state.drawn, v.state.ms] : [0, 0]"
    n, ms = d.execute_script(js)
    return int(n), float(ms)


#: The clock offset's round trips: at least 5, then until one is within ± this [ms] (at most
#: :data:`OFFSET_TRIES`).  Best of 5 alone read 40.7 ± 46 ms at load 10 on 2 cores (latencies
#: of −42 ms): the offset is only as good as its round trip.
OFFSET_PM_MS = 1.5
OFFSET_TRIES = 60


def clock_offset(d: Any) -> tuple[float, float]:
    """(page clock − Python clock, ± half the round trip) [ms]: the round trip with the
    smallest half of at least 5, and of more until one is within ± :data:`OFFSET_PM_MS`."""
    best = (math.inf, math.inf)
    for i in range(OFFSET_TRIES):
        if i >= 5 and best[1] <= OFFSET_PM_MS:
            break
        a = time.time()
        js = float(d.execute_script("return performance.timeOrigin + performance.now()"))
        b = time.time()
        half = (b - a) * 500.0
        if half < best[1]:
            best = (js - (a + b) * 500.0, half)
    return best


def _thread_group(kind: str, name: str) -> str:
    """A Chromium thread's part of the work: ``<process type>:<part>``."""
    if name.startswith("Thread<"):  # SwiftShader's rasteriser workers (marl)
        return f"{kind}:swiftshader"
    return f"{kind}:{THREAD_PARTS.get(name, 'main' if name == 'chromium' else 'other')}"


#: Chromium's thread names (as /proc shows them, 15 characters) → the part of the work.
THREAD_PARTS = {
    "VizCompositorTh": "display-compositor",
    "Compositor": "compositor",
    "ThreadPoolForeg": "raster-workers",
    "Chrome_ChildIOT": "io",
    "Chrome_IOThread": "io",
}


def cpu_seconds(pid: int, threads: bool = False) -> dict[str, float]:
    """CPU time [s] (user + system) of process ``pid`` and its descendants by Chromium
    process type (``renderer``, ``gpu-process``, ... ``browser`` for the rest), or with
    ``threads`` by ``<type>:<part>`` (:func:`_thread_group`: ``renderer:main`` the page's
    JavaScript, style, layout and paint; ``gpu-process:main`` the GL command decoder;
    ``gpu-process:swiftshader`` the software rasteriser; ``gpu-process:display-compositor``
    the software compositing of the page...).  Linux ``/proc``, 0 where unreadable."""
    tick = os.sysconf("SC_CLK_TCK")
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                parent[int(d.name)] = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
    out: dict[str, float] = {}
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            cmd = Path(f"/proc/{p}/cmdline").read_bytes().replace(b"\0", b" ").split()
        except OSError:  # (Chromium rewrites its children's argv as one string)
            cmd = []
        kind = next((c[7:].decode() for c in cmd if c.startswith(b"--type=")), "browser")
        for key, secs in _task_times(p, tick, threads):
            k = _thread_group(kind, key) if threads else kind
            out[k] = out.get(k, 0.0) + secs
        todo.extend(c for c, pp in parent.items() if pp == p)
    return out


def _task_times(pid: int, tick: int, threads: bool) -> list[tuple[str, float]]:
    """(thread name, CPU s) of each thread of ``pid``, or ("", CPU s) of the process."""
    paths = (
        list(Path(f"/proc/{pid}/task").glob("*/stat")) if threads else [Path(f"/proc/{pid}/stat")]
    )
    out = []
    for path in paths:
        try:
            st = path.read_text()
        except OSError:
            continue
        f = st.rsplit(")", 1)[1].split()
        out.append((st[st.index("(") + 1 : st.rindex(")")], (int(f[11]) + int(f[12])) / tick))
    return out


def delta(a: dict[str, float], b: dict[str, float]) -> float:
    return sum(b.values()) - sum(a.values())


def pct(v: list[float], q: float) -> float | None:
    if not v:
        return None
    s = sorted(v)
    return float(s[min(len(s) - 1, max(0, math.ceil(q / 100.0 * len(s)) - 1))])
