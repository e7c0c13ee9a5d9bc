"""``dentnav bench navigate`` with the WebGL views: the views' cost keys against the run's own
accounting (the CPU by thread adds up to the CPU by process; a draw's cost is reported for
every page that drew).  Nothing about speed."""

from __future__ import annotations

import json
import os

import pytest

from dentnav.cli import main
from dentnav.cli._bench_browser import OFFSET_PM_MS, _thread_group, clock_offset
from tests.navigation.station.browser import require_browser

pytest.importorskip("aiohttp", reason="station extra: aiohttp")


@pytest.mark.parametrize(
    ("kind", "name", "group"),
    [
        ("gpu-process", "Thread<03>", "gpu-process:swiftshader"),
        ("gpu-process", "VizCompositorTh", "gpu-process:display-compositor"),
        ("gpu-process", "chromium", "gpu-process:main"),
        ("renderer", "Compositor", "renderer:compositor"),
        ("renderer", "ThreadPoolForeg", "renderer:raster-workers"),
        ("renderer", "DedicatedWorker", "renderer:other"),
    ],
)
def test_thread_groups(kind, name, group):
    assert _thread_group(kind, name) == group


class SlowThenFastPage:
    """A page whose clock reads 3 ms ahead, answering its first ``slow`` calls 40 ms late."""

    def __init__(self, slow: int) -> None:
        self.calls, self.slow = 0, slow

    def execute_script(self, js: str) -> float:
        import time

        self.calls += 1
        if self.calls <= self.slow:
            time.sleep(0.04)
            return time.time() * 1e3 + 3.0  # read at the end of a long trip: biased ≈ +20 ms
        return time.time() * 1e3 + 3.0


def test_the_clock_offset_waits_for_a_short_round_trip():
    page = SlowThenFastPage(slow=8)
    offset, pm = clock_offset(page)
    assert page.calls >= 9 and pm <= OFFSET_PM_MS
    assert abs(offset - 3.0) <= pm + 0.5, (offset, pm)


def test_a_tiny_run_with_views_reports_what_a_draw_costs(capsys):
    require_browser()
    argv = ["bench", "navigate", "--json", "--clients", "1", "--seconds", "2", "--warmup",
            "3", "--frames", "20"]  # fmt: skip
    rc = main(argv)
    out = capsys.readouterr()
    assert rc == 0, out.err
    d = json.loads(out.out)
    assert d["views"] == "every frame" and d["webgl"].startswith("WebGL2: ok"), d["webgl"]
    (fps,) = d["fps_displayed_clients"]
    (views_fps,) = d["views_fps"]
    (per_draw,) = d["views_cpu_ms_per_draw"]
    if views_fps > 0:
        assert set(per_draw) == {"page", "gpu_main", "swiftshader"}
        assert all(v >= 0.0 for v in per_draw.values()), per_draw
    else:
        assert per_draw is None
    threads = d["cpu_ms_per_frame_threads"]
    assert "renderer:main" in threads and all(v > 0 for v in threads.values()), threads
    if fps > 0:  # the parts (≥ 0.05 ms each, rounded) add up to the processes' total
        (total,) = d["cpu_ms_per_frame"]["browsers"]
        assert sum(threads.values()) == pytest.approx(total, abs=0.05 * len(threads) + 1.0)
    assert d["load"]["cpus"] == os.cpu_count()
