"""Benchmark: campaign throughput (trials per minute) against the worker count (JSON).

Runs the same seeded short trials (:func:`robot.sim.campaign.trial_configs`: a 2 mm hole in
a still jaw, minimal calibration effort, no error budget — the cost of a trial's set-up and
loop, not of a full procedure) through :func:`robot.sim.parallel.map_trials` once per worker
count, and reports per count ``trials``, ``seconds`` (wall), ``trials_per_minute`` and
``speedup`` against the first count, whether the per-trial results were identical to the
first count's (``same_results``: the determinism claim), and the machine's load
(``os.getloadavg()`` before and after each run, and the cores) — on a shared machine the
speedup is bounded by the cores the others leave free.

``--dask`` adds a run on a local dask.distributed cluster of the largest worker count.

Run:  nice -n 10 python benchmarks/bench_campaign.py [--trials 4] [--workers 1,2] [--dask]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from typing import Any

from robot.sim.campaign import trial_configs
from robot.sim.closed_loop import ClosedLoopTrial
from robot.sim.parallel import Engine, default_workers, map_trials

#: The short trial (see the module docstring).
SHORT = {
    "drill_depth": 2e-3, "motion": False, "jerk": False, "budget": False, "handeye_poses": 10,
    "handeye_frames": 3, "registration_frames": 10, "fiducials": 4, "max_time": 4.0,
}  # fmt: skip

_TIMING = ("wall_time", "loop_wall_time", "realtime_factor", "tick_us_median")


def _trial(cfg: Any) -> dict[str, Any]:
    """One trial's seeded figures (its wall-clock timings left out)."""
    d = ClosedLoopTrial(cfg).run().to_dict()
    for key in _TIMING:
        d.pop(key, None)
    return d


def _key(rows: list[dict[str, Any]]) -> str:
    return json.dumps(rows, sort_keys=True, default=str)


def _run(configs: list[Any], engine: Engine) -> tuple[dict[str, Any], str]:
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    rows = map_trials(_trial, configs, engine=engine)
    dt = time.perf_counter() - t0
    return {
        "engine": engine.describe(),
        "workers": engine.n_workers,
        "trials": len(configs),
        "seconds": round(dt, 2),
        "trials_per_minute": round(60.0 * len(configs) / dt, 3),
        "loadavg_before": [round(x, 2) for x in load0],
        "loadavg_after": [round(x, 2) for x in os.getloadavg()],
    }, _key(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=4)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts (1,2)")
    ap.add_argument("--dask", action="store_true", help="also a local dask cluster")
    a = ap.parse_args(argv)
    counts = [int(w) for w in a.workers.split(",")]
    configs = trial_configs(a.trials, a.seed, **SHORT)
    runs, ref = [], None
    for w in counts:
        r, key = _run(configs, Engine(workers=w))
        ref = key if ref is None else ref
        r["same_results"] = key == ref
        runs.append(r)
    if a.dask:
        r, key = _run(configs, Engine(workers=max(counts), dask_local=True))
        r["same_results"] = key == ref
        runs.append(r)
    base = runs[0]["trials_per_minute"]
    for r in runs:
        r["speedup"] = round(r["trials_per_minute"] / base, 3) if base > 0 else math.nan
    out = {
        "benchmark": "campaign",
        "trial": "short: 2 mm hole, still jaw, minimal calibration, no budget",
        "cpu_count": os.cpu_count(),
        "usable_cores": default_workers(),
        "runs": runs,
    }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
