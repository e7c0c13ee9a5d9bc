"""Simulated stereo frame render time: the freehand world and the robot camera (JSON).

Three renders of comparable scenes (two markers, 10 LEDs, 640×480 per image), timed in
interleaved rounds in one run:

- ``freehand``: :meth:`navigation.sim.world.SimWorld.render` (patient + handpiece marker);
- ``robot``: :meth:`robot.sim.camera.MarkerScene.render` on the robot scene's
  :class:`~robot.sim.camera.LoopCamera` (tool + patient marker at ~0.6 m);
- ``fresh``: the same robot scene on a plain :class:`~navigation.sim.camera.SimulatedStereoCamera`
  (default config: a fresh read-noise field every frame, the exact reference path);
- ``numpy``: the baseline, one ``standard_normal((480, 640), float32)`` draw.

Reported: median ms per stereo frame and ratios against ``numpy`` and ``fresh`` measured in
the same run (the machine's load cancels out of the ratios).

Usage: ``python benchmarks/bench_sim_render.py [--frames 200] [--rounds 3]``
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable

import numpy as np

from navigation.markers.geometry import default_markers
from navigation.sim.camera import SimulatedStereoCamera
from navigation.sim.world import SimWorld
from navigation.vision.camera import bumblebee2
from planning import se3
from robot.sim.camera import LoopCamera, MarkerScene


def _time(fn: Callable[[int], object], n: int) -> list[float]:
    out = []
    for k in range(n):
        t0 = time.perf_counter()
        fn(k)
        out.append(time.perf_counter() - t0)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()

    world = SimWorld.default(seed=1)
    T_tool = world.T_cam_tool(world.T_cam_ct(0.0) @ world.T_ct_tip_working(0.0))
    rig = bumblebee2()
    geoms = {m.name: m for m in default_markers()}
    markers = {"tool": geoms["T"], "patient": geoms["L"]}
    poses = {
        "tool": se3.frame_from_z((0.0, 0.5, -0.85), (0.05, 0.0, 0.6)),
        "patient": se3.frame_from_z((0.0, 0.5, -0.85), (-0.05, 0.0, 0.6)),
    }
    robot = MarkerScene(LoopCamera(rig, seed=1), markers)
    fresh = MarkerScene(SimulatedStereoCamera(rig, seed=1), markers)
    rng = np.random.default_rng(1)
    cases: dict[str, Callable[[int], object]] = {
        "numpy": lambda k: rng.standard_normal((480, 640), dtype=np.float32),
        "freehand": lambda k: world.render(k / 48.0, {"tool": T_tool}),
        "robot": lambda k: robot.render(poses, k / 60.0),
        "fresh": lambda k: fresh.render(poses, k / 60.0),
    }
    times: dict[str, list[float]] = {name: [] for name in cases}
    for fn in cases.values():  # warm-up
        _time(fn, 5)
    names = list(cases)
    for r in range(args.rounds):
        for name in names[r % len(names) :] + names[: r % len(names)]:
            times[name] += _time(cases[name], args.frames)
    med = {name: statistics.median(t) for name, t in times.items()}
    report = {
        "frames_per_round": args.frames,
        "rounds": args.rounds,
        "ms_median": {name: v * 1e3 for name, v in med.items()},
        "ratio_vs_numpy": {name: med[name] / med["numpy"] for name in cases},
        "ratio_vs_fresh": {name: med[name] / med["fresh"] for name in cases},
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
