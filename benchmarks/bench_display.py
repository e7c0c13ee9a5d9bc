"""Navigation display: time per frame of a simulated freehand session (JSON).

A synthetic session on the phantom: the tip approaches from 20 mm above the entry, aligns
and drills to the planned depth, with a 10 Hz, 0.15 mm tremor and a slow drift, sampled at
the video rate, with a short tracking dropout.  Each frame is rendered into the full
1600×900 dashboard.

Cases (median over ``rounds`` of the mean per frame [ms]):

- ``full_redraw_ms``: update + ``render(full=True)`` (every artist drawn; the baseline);
- ``blit_ms``: update + ``render()`` (static background restored, per-frame artists drawn,
  moved slices redrawn into the background);
- ``blit_png_ms``: blit + PNG encode + atomic write of the numbered frame;
- ``blit_png_video_ms``: the same plus MJPG ``.avi`` video;
- ``speedup = full_redraw_ms / blit_ms``; ``fps_blit_png_video`` = 1000 / blit_png_video_ms.

Usage: ``python benchmarks/bench_display.py [--frames 60] [--rounds 3] [--fps 10]``
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from navigation.display import Dashboard, DisplayState, FrameWriter
from planning import se3
from planning.phantom import PhantomSpec, make_phantom

MM = 1e-3


def session(frames: int, fps: float, seed: int = 0) -> list[DisplayState]:
    """States of a synthetic approach–align–drill session at ``fps``."""
    ph = make_phantom(PhantomSpec(seed=seed))
    imp = ph.plan.implant()
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0, 2 * np.pi, 3)
    out = []
    for k in range(frames):
        t = k / fps
        s = k / max(frames - 1, 1)
        depth = -20 * MM + s * (20 * MM + imp.drill_depth)  # from 20 mm above to depth
        lateral = (1 - s) * 4 * MM
        tremor = 0.15 * MM * np.sin(2 * np.pi * 10 * t + phase)
        drift = 0.3 * MM * np.sin(2 * np.pi * 0.2 * t + phase)
        p = np.array([lateral, 0.0, depth]) + tremor + drift * np.array([1, 1, 0])
        tilt = (1 - s) * np.radians(8) + np.radians(0.5)
        T = imp.T_ct_path @ se3.frame_from_z((np.sin(tilt), 0, np.cos(tilt)), p)
        stale = frames // 2 <= k < frames // 2 + 3
        out.append(DisplayState(ph.plan, volume=ph.volume, T_ct_tip=T, timestamp=t, stale=stale))
    return out


def _time(fn: Callable[[DisplayState], object], states: list[DisplayState]) -> float:
    t0 = time.perf_counter()
    for st in states:
        fn(st)
    return (time.perf_counter() - t0) / len(states) * 1000.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--fps", type=float, default=10.0)
    args = ap.parse_args(argv)
    states = session(args.frames, args.fps)
    dash = Dashboard()
    dash.update(states[0])
    dash.render()  # first draw (static background) outside the timings
    results: dict[str, list[float]] = {k: [] for k in ("full", "blit", "png", "video")}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):

            def full(st: DisplayState) -> None:
                dash.update(st)
                dash.render(full=True, copy=False)

            def blit(st: DisplayState) -> None:
                dash.update(st)
                dash.render(copy=False)

            results["full"].append(_time(full, states))
            results["blit"].append(_time(blit, states))
            for key, video in (("png", None), ("video", "session.avi")):
                fw = FrameWriter(Path(tmp) / f"{key}{r}", fps=args.fps, video=video)

                def write(st: DisplayState, fw: FrameWriter = fw) -> None:
                    blit(st)
                    fw.write(dash.render(copy=False))

                results[key].append(_time(write, states))
                fw.close()
    med = {k: statistics.median(v) for k, v in results.items()}
    w, h = dash.size
    print(
        json.dumps(
            {
                "frames": args.frames,
                "size_px": [w, h],
                "full_redraw_ms": round(med["full"], 2),
                "blit_ms": round(med["blit"], 2),
                "blit_png_ms": round(med["png"], 2),
                "blit_png_video_ms": round(med["video"], 2),
                "speedup": round(med["full"] / med["blit"], 2),
                "fps_blit_png_video": round(1000.0 / med["video"], 1),
            },
            indent=2,
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
