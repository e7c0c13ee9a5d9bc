"""``dentnav bench navigate`` with the WebGL views: the views' cost keys against the run's own
accounting (the CPU by thread adds up to the CPU by process; a draw's cost is reported for
every page that drew).  Nothing about speed."""

from __future__ import annotations

import json
import os

import pytest

from dentnav.cli import main
from dentnav.cli._bench_browser import _thread_group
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
