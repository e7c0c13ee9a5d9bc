"""``dentnav bench controller``: one control tick of the drill-axis QP vs pink (JSON).

A tick = Pinocchio model update + QP build + OSQP solve, timed over a recorded approach /
alignment / feed sequence; pink (pin-pink) with daqp and with osqp solves the same states
with the closest equivalent tasks and the same limits (see :mod:`robot.sim.bench_controller`).

``--json`` keys: ``tick_us_median``, ``tick_us_p95``, ``pink_daqp_us_median``,
``pink_daqp_us_p95``, ``pink_osqp_us_median``, ``pink_osqp_us_p95``, ``pink_daqp_ratio`` and
``pink_osqp_ratio`` (pink median ÷ ours), ``pink_*_dq_diff_median`` (largest joint-velocity
difference [rad/s] to our command, median over ticks), ``solver_ok_fraction``, ``ticks``,
``numpy_ufunc_us`` (cost of one small numpy call in this run: the machine's load),
``target_us`` (50), ``target_ratio_vs_pink_daqp`` (2.4), ``meets_targets``.
Needs the ``bench`` extra (pin-pink, daqp).
"""

from __future__ import annotations

import argparse
import warnings

from dentnav.cli._io import emit_json


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--ticks", type=int, default=1500, help="control ticks to record (default 1500)"
    )
    parser.add_argument(
        "--pink-ticks",
        type=int,
        default=None,
        metavar="N",
        help="replay only N of the recorded states through pink (default: all)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the start pose and plan")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    from robot.sim.bench_controller import run_benchmark

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # qpsolvers' dense → sparse conversion notices
        out = run_benchmark(args.ticks, args.seed, args.pink_ticks)
    if args.json:
        emit_json(out)
    else:
        print(
            f"tick {out['tick_us_median']:.1f} µs median ({out['tick_us_p95']:.1f} p95); "
            f"pink+daqp {out['pink_daqp_us_median']:.1f} µs ({out['pink_daqp_ratio']:.2f}×), "
            f"pink+osqp {out['pink_osqp_us_median']:.1f} µs ({out['pink_osqp_ratio']:.2f}×)"
        )
    return 0
