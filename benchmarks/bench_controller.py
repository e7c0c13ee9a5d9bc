"""Control-tick benchmark of the drill-axis QP controller vs pink + daqp / osqp (JSON).

Same as ``dentnav bench controller --json`` (see :mod:`robot.sim.bench_controller` for what is
measured and how pink is given the same problem).

Usage: ``python benchmarks/bench_controller.py [--ticks 1500] [--seed 0]``
"""

from __future__ import annotations

import argparse
import json
import warnings

from robot.sim.bench_controller import run_benchmark


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=1500)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = run_benchmark(args.ticks, args.seed)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
