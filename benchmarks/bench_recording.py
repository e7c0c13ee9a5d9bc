"""Recording overhead: tracking time per frame with and without recording, same run (JSON).

The simulated scene (3 markers, 2 stray reflections, 640×480) is rendered once; then the
same frames are tracked in interleaved rounds of three conditions:

- ``none``: ``tracker.process(frame)`` only (the baseline);
- ``poses``: plus ``Recorder(frames=False).record(...)`` (marker results, points);
- ``spots``, ``zlib``, ``raw``: plus ``Recorder(frames=True, codec=...).record(..., frame=frame)``
  — the stereo images stored as their spots above the floor (the default, exact for the
  tracker), losslessly compressed, or raw (≈ 0.6 MB per frame, format 1's only choice).

``mb_per_s`` is the file size per second of camera at ``--fps`` (bytes per frame × fps).

Paced at the camera rate (48 Hz, the Bumblebee2's), the time measured is the loop's work per
frame (tracking + the ``record`` call), while the recorder's thread writes in the background
and competes for the CPU and the GIL as it would in a session.  ``ratio_*`` = median time
with recording ÷ median time without.  An unpaced round shows what happens when frames come
faster than the disk: records are dropped (``dropped``), tracking is not slowed.

Usage: ``python benchmarks/bench_recording.py [--frames 96] [--rounds 3]``
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from navigation.markers.geometry import default_markers
from navigation.sim.camera import SimulatedSource, SimulatedStereoCamera
from navigation.sim.scene import DEFAULT_ROLES, SimScene
from navigation.tracking.recording import Recorder
from navigation.tracking.tracker import Tracker
from navigation.vision.camera import bumblebee2


def _frames(n: int, fps: float) -> list:
    markers = default_markers()
    rig = bumblebee2()
    scene = SimScene({m.name: m for m in markers}, DEFAULT_ROLES)
    return list(SimulatedSource(SimulatedStereoCamera(rig, seed=1), scene, n, fps, stray=2))


def _run(tracker, frames, mode: str, directory: Path, fps: float | None) -> dict:
    rec = None
    if mode != "none":
        path = directory / f"{mode}-{time.perf_counter_ns()}.dnrec"
        frames_kept = mode != "poses"
        codec = mode if frames_kept else "raw"
        rec = Recorder(path, frames=frames_kept, codec=codec, queue_size=64)
    times = []
    record_times = []
    t_start = time.perf_counter()
    for k, frame in enumerate(frames):
        if fps is not None:
            delay = t_start + k / fps - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        t0 = time.perf_counter()
        result = tracker.process(frame)
        t1 = time.perf_counter()
        if rec is not None:
            rec.record(result.timestamp, result.markers, frame=frame, points=result.points.points)
        t2 = time.perf_counter()
        times.append(t2 - t0)
        record_times.append(t2 - t1)
    out = {"times": times, "record_times": record_times, "dropped": 0, "bytes": 0}
    if rec is not None:
        t0 = time.perf_counter()
        summary = rec.close()
        out.update(dropped=summary.dropped, bytes=summary.bytes, close_s=time.perf_counter() - t0)
        summary.path.unlink()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=96)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--fps", type=float, default=48.0)
    args = parser.parse_args()
    frames = _frames(args.frames, args.fps)
    tracker = Tracker(bumblebee2(), default_markers())
    for f in frames[:5]:  # warm-up (identifier tables, caches)
        tracker.process(f)
    modes = ("none", "poses", "spots", "zlib", "raw")
    recorded = modes[1:]
    acc = {m: {"times": [], "record_times": [], "dropped": 0, "bytes": 0} for m in modes}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            k = r % len(modes)
            for m in modes[k:] + modes[:k]:  # rotate the order: no position bias
                res = _run(tracker, frames, m, Path(tmp), args.fps)
                acc[m]["times"] += res["times"]
                acc[m]["record_times"] += res["record_times"]
                acc[m]["dropped"] += res["dropped"]
                acc[m]["bytes"] = res["bytes"]
        flat = {m: _run(tracker, frames, m, Path(tmp), None) for m in modes}
    med = {m: statistics.median(acc[m]["times"]) for m in modes}
    mean = {m: statistics.fmean(acc[m]["times"]) for m in modes}
    flat_mean = {m: statistics.fmean(flat[m]["times"]) for m in modes}
    per_frame = {m: acc[m]["bytes"] / args.frames for m in recorded}
    report = {
        "frames_per_round": args.frames,
        "rounds": args.rounds,
        "paced_fps": args.fps,
        "baseline_ms_median": med["none"] * 1e3,
        "ms_median": {m: med[m] * 1e3 for m in recorded},
        "ratio": {m: med[m] / med["none"] for m in recorded},
        "ratio_mean": {m: mean[m] / mean["none"] for m in recorded},
        "record_call_us_median": {
            m: statistics.median(acc[m]["record_times"]) * 1e6 for m in recorded
        },
        "bytes_per_frame": per_frame,
        "mb_per_s": {m: per_frame[m] * args.fps / 1e6 for m in recorded},
        "dropped_paced": {m: acc[m]["dropped"] for m in recorded},
        "unpaced_ratio": {m: flat_mean[m] / flat_mean["none"] for m in recorded},
        "unpaced_dropped": {m: flat[m]["dropped"] for m in recorded},
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
