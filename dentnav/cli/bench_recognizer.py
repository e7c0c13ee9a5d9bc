"""``dentnav bench recognizer``: neural vs geometric marker recognition on the same frames.

Rendered held-out frames of one marker (default rig, 0.3–0.8 m, tilt ≤ 55°, half of them with
one LED hidden, 2 stray reflections per image, 0.1 px centroid noise added to the detected
blobs); see :mod:`navigation.sim.bench_recognizer`.

``--json`` keys: ``neural`` and ``geometric``, each with ``class_accuracy``,
``wrong_marker_rate``, ``rotation_error_deg_median``, ``rotation_error_deg_p95``,
``rotation_error_deg_per_axis`` (``x``/``y``/``z`` → ``median``/``p95``),
``position_error_mm_median``/``_p95``, ``us_per_marker``, ``congruent_views``; ``neural`` also
``raw_rotation_error_deg_*`` (the network's own rotation, before SVD); ``monocular`` (left camera
only, network + PnP) the same plus ``position_error_mm_median``, ``depth_error_mm_median``,
``lateral_error_mm_median``, ``expected_depth_sigma_mm_median``, ``ambiguous_rate``.
Each of the three also ``one_led_hidden`` (``class_accuracy``, ``frames``: the frames with
exactly one LED hidden).  ``single_view_one_led_hidden``: the network alone on ``--views``
one-camera views with one LED hidden, next to the maximum-likelihood classifier and the share
of *twinned* views no recognizer can be sure of, overall and per tilt band
(:func:`navigation.sim.bench_recognizer.single_view_ambiguity`).  Top level: ``frames``, ``seed``,
``congruent_frames`` (views no method can identify, left out of ``class_accuracy``),
``weights``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from dentnav.cli._io import emit_json


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--frames", type=int, default=300, help="held-out frames (default 300)")
    parser.add_argument("--seed", type=int, default=20240, help="seed of the frames")
    parser.add_argument("--stray", type=int, default=2, help="stray reflections per image")
    parser.add_argument(
        "--views", type=int, default=1000, help="single-view ambiguity samples (default 1000)"
    )
    parser.add_argument(
        "--weights", type=Path, default=None, help="weights file (default: shipped)"
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    from navigation.neural._torch import require_torch
    from planning.errors import InputError

    if args.frames < 1:
        raise InputError(field="--frames", value=args.frames, expected="≥ 1")
    if args.views < 10:
        raise InputError(field="--views", value=args.views, expected="≥ 10")
    torch = require_torch()
    torch.set_num_threads(1)
    from navigation.neural.recognizer import NeuralRecognizer
    from navigation.sim.bench_recognizer import run_benchmark, single_view_ambiguity
    from navigation.vision.camera import bumblebee2

    rec = NeuralRecognizer.load(args.weights)
    out = run_benchmark(rec, frames=args.frames, seed=args.seed, stray=args.stray)
    out["single_view_one_led_hidden"] = single_view_ambiguity(
        rec, bumblebee2().left, n=args.views, seed=args.seed + 1
    )
    if args.json:
        emit_json(out)
    else:
        for key in ("neural", "geometric", "monocular"):
            b = out[key]
            print(
                f"{key:10s} class {b['class_accuracy']:.4f}  rot {b['rotation_error_deg_median']:.3f}° "
                f"median ({b['rotation_error_deg_p95']:.3f}° p95)  pos "
                f"{b['position_error_mm_median']:.3f} mm  {b['us_per_marker']:.0f} µs/marker"
            )
        sv = out["single_view_one_led_hidden"]
        for band, b in sv["by_tilt_deg"].items():
            print(
                f"one camera, one LED hidden, tilt {band}°: network "
                f"{b['network_class_accuracy']:.3f}, ML {b['ml_class_accuracy']:.3f}, "
                f"twinned {b['twinned_fraction']:.2f} ({b['views']} views)"
            )
    return 0
