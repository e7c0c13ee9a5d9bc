"""``dentnav bench tracking --json``: tracking pipeline throughput and accuracy.

Pre-renders ``--frames`` simulated stereo pairs (640×480, the T, L and Seven markers and
3 stray spots) as live sequences (48 frames of a hand's motion, then a jump to a new
scene), then times :meth:`navigation.tracking.tracker.Tracker.process` on one core, the
tracker in its default tracking mode (windows around the predicted LEDs, full search on
loss and every 12 frames).  ``--json`` keys (see :mod:`navigation.sim.bench_tracking`):
``pairs_per_s``, ``ms_per_pair``, ``floor_ms``, ``floor_ratio`` (time per pair ÷ a bare
``cv2.threshold`` of both images, same run), ``windowed_fraction`` (frames tracked in
windows), ``stages_ms`` (blobs, stereo, identify of the full search),
``identified_fraction``, ``wrong_poses``, ``status_counts``, ``position_error_mm_rms``,
``rotation_error_deg_rms``, ``acquisition`` (independent scenes searched in full:
``pairs_per_s``, ``ms_per_pair``, ``floor_ratio``, ``cpu_ms_per_pair``, accuracy),
``scaling`` (``markers_12`` and ``stray_50``: ``time_ratio``, ``ms_per_pair``,
``identified_fraction``, ``wrong_poses``; ``markers_12_stray_50`` and
``markers_3_stray_0``, the rows of ``scaling_ratio``), ``scaling_ratio`` (12 markers with
50 strays ÷ 3 markers with none), ``kernels`` (``"numba"``: the compiled kernels of
:mod:`navigation.vision.kernels` ran, warmed up before the timing; ``"numpy"``: the numpy
path — without numba, or with ``DENTNAV_KERNELS=numpy``), ``numpy_call_us`` (cost of one small numpy call in this
run: how loaded the machine was), ``cpu`` (``pairs_per_s``, ``ms_per_pair``, ``floor_ms``,
``floor_ratio``, ``scaling_time_ratio``, ``scaling_ratio``, ``acquisition_ms_per_pair``
from the thread's CPU time, which a shared machine's other processes do not inflate, and
``live_stages_ms``: ``windowed_frame``, ``windows_blobs``, ``full_frame`` — the CPU time
of a frame tracked in windows, of its detection in windows, and of a full-frame search),
``targets``, ``meets_targets``.
"""

from __future__ import annotations

import argparse

from dentnav.cli._io import emit_json


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--frames", type=int, default=200, help="stereo pairs (default 200)")
    parser.add_argument("--repeats", type=int, default=3, help="timing passes (best of)")
    parser.add_argument("--seed", type=int, default=0, help="scene seed")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    from navigation.sim.bench_tracking import run_benchmark

    out = run_benchmark(args.frames, args.seed, args.repeats)
    if args.json:
        emit_json(out)
    else:
        s = out["scaling"]
        print(
            f"{out['pairs_per_s']:.0f} pairs/s ({out['ms_per_pair']:.3f} ms/pair, "
            f"{out['floor_ratio']:.1f}× the threshold floor); identified "
            f"{100 * out['identified_fraction']:.1f} %, position "
            f"{out['position_error_mm_rms']:.3f} mm RMS, rotation "
            f"{out['rotation_error_deg_rms']:.3f}° RMS; 12 markers "
            f"{s['markers_12']['time_ratio']:.2f}×, 50 strays {s['stray_50']['time_ratio']:.2f}×, "
            f"12 markers with 50 strays {out['scaling_ratio']:.2f}× 3 with none; "
            f"{100 * out['windowed_fraction']:.0f} % of the frames tracked in windows; "
            f"{out['kernels']} kernels"
        )
    return 0
