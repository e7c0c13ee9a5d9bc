"""Benchmark: real-time factor of the closed loop with the tracker in the loop (JSON).

Runs the loop of one prepared trial (:class:`robot.sim.closed_loop.ClosedLoopTrial`, drifting jaw)
for ``--seconds`` of simulated time and reports, in the same run:

* ``realtime_factor`` — simulated / wall seconds of the loop (1 kHz control, PyBullet servo
  stepping, camera at 60 Hz: rendering, tracking, pose refinement, filtering);
* ``realtime_factor_cpu`` — simulated / this process's CPU seconds (less sensitive to other
  processes on a shared machine);
* per-component costs: ``tick_us`` (wall per control tick), ``controller_us`` (model update
  + QP build + solve), ``render_ms`` / ``track_ms`` per camera frame (tracking includes the
  anisotropic refinement);
* the baseline: the same loop with the ground-truth axis (no camera), ``baseline_tick_us``,
  and ``camera_overhead_ratio`` = tick_us / baseline_tick_us.

``--worker`` renders and tracks in a worker process (:mod:`robot.sim.camera_worker`).

Run:  python benchmarks/bench_closed_loop.py [--seconds 3] [--worker]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from navigation.sim.patient_motion import PatientMotion
from robot.sim.campaign import MOTION_CENTER
from robot.sim.closed_loop import ClosedLoopTrial, TrialConfig
from robot.sim.ground_truth_axis import GroundTruthAxis
from robot.sim.scene import SceneConfig


def _run(trial: ClosedLoopTrial, seconds: float) -> tuple[float, float, float, int]:
    n = round(seconds / trial.scene.world.dt)
    ctrl = 0.0
    c0, w0 = time.process_time(), time.perf_counter()
    for _ in range(n):
        ctrl += trial.tick().tick_time
    return time.perf_counter() - w0, time.process_time() - c0, ctrl, n


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--worker", action="store_true", help="camera in a worker process")
    args = ap.parse_args(argv)
    motion = PatientMotion.typical(1, center=MOTION_CENTER)
    cfg = TrialConfig(
        seed=1, motion=motion, budget=False, max_time=60.0, scene=SceneConfig(worker=args.worker)
    )
    trial = ClosedLoopTrial(cfg)
    trial.prepare()
    feed = trial.scene.feed
    r0, k0, f0 = feed.render_time, feed.track_time, feed.rendered
    wall, cpu, ctrl, n = _run(trial, args.seconds)
    frames = feed.rendered - f0
    out = {
        "simulated_s": n * trial.scene.world.dt,
        "realtime_factor": n * trial.scene.world.dt / wall,
        "realtime_factor_cpu": n * trial.scene.world.dt / cpu,
        "tick_us": wall / n * 1e6,
        "controller_us": ctrl / n * 1e6,
        "frames": frames,
        "render_ms": (feed.render_time - r0) / max(frames, 1) * 1e3,
        "track_ms": (feed.track_time - k0) / max(frames, 1) * 1e3,
    }
    # baseline: the same loop, the axis from the ground truth (no camera)
    path = trial.implant.T_ct_path
    trial.loop.axis_source = GroundTruthAxis(trial.scene.world, trial.scene.T_jaw_ct @ path)
    wall_b, _, _, nb = _run(trial, args.seconds)
    out["baseline_tick_us"] = wall_b / nb * 1e6
    out["camera_overhead_ratio"] = out["tick_us"] / out["baseline_tick_us"]
    out["camera_worker"] = bool(args.worker)
    out["load_average_1min"] = float(np.round(_load(), 2))
    trial.close()
    print(json.dumps(out, indent=2))
    return out


def _load() -> float:
    try:
        import os

        return os.getloadavg()[0]
    except OSError:
        return float("nan")


if __name__ == "__main__":
    main()
