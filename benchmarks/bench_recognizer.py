"""Neural vs geometric marker recognition on the same held-out frames (JSON on stdout).

Thin wrapper of :func:`navigation.sim.bench_recognizer.run_benchmark` (also ``dentnav bench recognizer
--json``).  Torch and BLAS are pinned to one thread so that the µs per marker compare the two
methods, not the thread pools.

Usage: ``python benchmarks/bench_recognizer.py [--frames 300] [--seed 20240] [--weights FILE]``
"""

from __future__ import annotations

import os

if __name__ == "__main__":  # before numpy / torch are imported
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--seed", type=int, default=20240)
    parser.add_argument("--weights", default=None)
    args = parser.parse_args(argv)
    from dentnav.cli import main as cli

    extra = ["--weights", args.weights] if args.weights else []
    return cli(
        [
            "bench",
            "recognizer",
            "--json",
            "--frames",
            str(args.frames),
            "--seed",
            str(args.seed),
            *extra,
        ]
    )


if __name__ == "__main__":
    sys.exit(main())
