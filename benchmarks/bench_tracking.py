"""Tracking benchmark (see :mod:`navigation.sim.bench_tracking`); prints one JSON object.

python benchmarks/bench_tracking.py [N_FRAMES]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core, before numpy loads
os.environ.setdefault("OMP_NUM_THREADS", "1")

import json
import sys

from navigation.sim.bench_tracking import run_benchmark

if __name__ == "__main__":
    frames = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    print(json.dumps(run_benchmark(frames), indent=2))
