"""``dentnav campaign``: accuracy campaign of simulated drilling, freehand or robot-held.

``--mode freehand`` runs :func:`navigation.sim.campaign.run_campaign` (navigated freehand
sessions with the tracker in the loop); ``--mode robot`` runs
``robot.sim.campaign.run_campaign(trials=, seed=, **options)`` (robot mode, imported only
then).  Both measure the drilled hole the same way (:mod:`planning.outcome`).

``--json`` keys (mm, degrees): ``entry_mm_mean``, ``entry_mm_sd``, ``entry_mm_p95``,
``entry_mm_max``, the same for ``apex_mm``, ``angle_deg`` and ``depth_mm`` (|depth|),
``depth_signed_mm_mean``, ``depth_stop_violations`` (true depth > plan + 0.1 mm), ``trials``,
``mode``, ``seconds`` (wall time), ``errors`` (the error model, in full),
``display_error_mm_mean`` and ``display_error_mm_p95`` (the displayed — freehand — or served
— robot — tip against the true tip over all guidance frames), ``coverage_95`` (trials whose
display error at the entry lies inside the predicted 95 % bound), ``coverage_95_frames`` (the
same over all frames), ``budget`` (with ``--budget``: per error source, what it adds to the
mean ``entry_mm``, ``apex_mm``, ``angle_deg`` and ``depth_mm``; robot mode adds the robot's
sources) and, in freehand mode, ``failed``.  ``--workers W`` runs robot trials (and a
``--budget``'s re-runs) over W processes.  ``--mode robot --faults all|LIST``
runs the fault campaign of :mod:`robot.sim.fault_campaign` instead and prints its summary
(``unsafe_trials``, ``sideways_violations``, ``depth_stop_violations``,
``max_sideways_mm``, ``reaction_ms_p95``, ``per_fault``).
``--out DIR`` also writes ``campaign_<mode>.json`` (with per-trial figures) and
``campaign_<mode>_hist.png`` (histograms of the deviations), atomically; ``--out`` is
checked (created, written to) before the first trial.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from dentnav.cli._io import emit_json, jsonable
from dentnav.cli._parallel import add_engine_arguments, cores, engine_scope
from planning.atomic import atomic_write_bytes, atomic_write_json
from planning.errors import DentnavError, FileAccessError, InputError
from planning.outcome_plot import histogram_png

MAX_TRIALS = 10000
SUMMARY = ("entry_mm", "apex_mm", "angle_deg", "depth_mm")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mode", choices=("freehand", "robot"), default="freehand")
    add_engine_arguments(parser)
    parser.add_argument("--trials", default="20", metavar="N", help="number of trials (20)")
    parser.add_argument("--seed", default="1", metavar="S", help="campaign seed (1)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--out", metavar="DIR", help="also write the JSON and a histogram PNG")
    parser.add_argument("--no-motion", action="store_true", help="keep the patient still")
    parser.add_argument("--jerk", action="store_true", help="add a sudden patient jerk")
    parser.add_argument(
        "--no-plan-perturbation", action="store_true", help="always the phantom's own plan"
    )
    parser.add_argument(
        "--centroid-noise-px", type=float, default=None, metavar="PX",
        help="LED centroid noise per camera (default: the error model's, 0.1 px)",
    )  # fmt: skip
    parser.add_argument(
        "--errors", default="realistic", metavar="MODEL",
        help="error model: realistic (default), ideal, or a JSON file of overrides "
        "(navigation.sim.error_model; echoed as 'errors')",
    )  # fmt: skip
    parser.add_argument(
        "--faults", default=None, metavar="all|LIST",
        help="robot mode: a fault campaign of --trials seeded scenarios instead, drawn from all "
        "fault kinds or a comma list of camera_bump, deviation, axial_jerk, solver, dropout, "
        "missed_frame, latency_spike, led_occlusion, stray_burst, jerk, bur_slip "
        "(robot.sim.fault_campaign)",
    )  # fmt: skip
    parser.add_argument(
        "--workers", default=str(cores()), metavar="W",
        help="processes for robot trials and --faults (default: all cores)",
    )  # fmt: skip
    parser.add_argument(
        "--budget", action="store_true",
        help="error budget: re-run with each error source off alone, then all off",
    )  # fmt: skip


def _errors(spec: str) -> Any:
    """The ``--errors`` model (imported only for a campaign)."""
    from navigation.sim.error_model import resolve

    return resolve(spec)


def _fault_kinds(spec: str) -> tuple[str, ...]:
    """``--faults all|LIST`` → the fault kinds."""
    from robot.sim.fault_campaign import FAULTS

    if spec == "all":
        return FAULTS
    kinds = tuple(k.strip() for k in spec.split(",") if k.strip())
    bad = [k for k in kinds if k not in FAULTS]
    if bad or not kinds:
        raise InputError(
            field="--faults", value=spec,
            expected=f"all or a comma list of {', '.join(FAULTS)} (the count is --trials)",
        )  # fmt: skip
    return kinds


def _faults(args: argparse.Namespace, n: int, seed: int) -> int:
    """``--faults all|LIST``: the robot fault campaign of ``--trials`` scenarios; its summary
    (JSON), and with ``--out`` every scenario in ``campaign_faults.json``."""
    if args.mode != "robot":
        raise InputError(field="--faults", value=f"--mode {args.mode}", expected="--mode robot")
    kinds = _fault_kinds(args.faults)
    workers = _int(args.workers, "--workers", 1, 64)
    if args.out:
        check_out_dir(args.out)
    from robot.sim.fault_campaign import run_fault_campaign

    t0 = time.perf_counter()
    result = run_fault_campaign(n, seed, kinds, workers=workers)
    summary = {**result["summary"], "seed": seed, "seconds": time.perf_counter() - t0}
    if args.out:
        path = atomic_write_json(Path(args.out) / "campaign_faults.json", jsonable(result))
        print(f"wrote {path}", file=sys.stderr)
    if args.json:
        emit_json(summary)
    else:
        print(
            f"fault campaign: {summary['trials']} scenarios, {summary['unsafe_trials']} unsafe, "
            f"largest sideways travel in bone {summary['max_sideways_mm']:.2f} mm, "
            f"{summary['depth_stop_violations']} over the depth stop"
        )
    return 0


def _int(text: str, field: str, lo: int, hi: int) -> int:
    try:
        value = int(text)
    except (TypeError, ValueError):
        raise InputError(field=field, value=text, expected=f"an integer {lo}–{hi}") from None
    if not lo <= value <= hi:
        raise InputError(field=field, value=value, expected=f"an integer {lo}–{hi}")
    return value


def _robot(trials: int, seed: int, options: dict[str, Any]) -> dict[str, Any]:
    """``robot.sim.campaign.run_campaign`` with the options it accepts (``out`` included: the
    robot campaign then writes its own files)."""
    try:
        from robot.sim.campaign import run_campaign
    except ImportError as exc:
        raise DentnavError(f"robot campaign not available: {exc}") from None
    params = inspect.signature(run_campaign).parameters
    if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        options = {k: v for k, v in options.items() if k in params}
    elif "out" not in params:
        options.pop("out", None)
    result = dict(run_campaign(trials=trials, seed=seed, **options))
    result["_wrote"] = "out" in options and options["out"] is not None
    return result


def check_out_dir(out_dir: str) -> Path:
    """Make sure ``--out`` is a directory this process can write in (created if missing).

    Raises :class:`FileAccessError` naming ``--out`` when it is a file, cannot be created
    or cannot be written, so a campaign never fails only after all its trials.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise FileAccessError(field="--out", value=str(out), expected="a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise FileAccessError(
            f"{exc.strerror or exc}", field="--out", value=str(out), expected="a writable directory"
        ) from None
    return out


def _write(out_dir: str, result: dict[str, Any]) -> list[Path]:
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise FileAccessError(field="--out", value=str(out), expected="a directory")
    out.mkdir(parents=True, exist_ok=True)
    mode = result.get("mode", "campaign")
    title = (
        f"dentnav campaign — {result.get('mode')} — {result.get('trials')} trials, "
        f"{result.get('depth_stop_violations')} depth-stop violations"
    )
    png = histogram_png(result, title)
    paths = [
        atomic_write_json(out / f"campaign_{mode}.json", jsonable(result)),
        atomic_write_bytes(out / f"campaign_{mode}_hist.png", png),
    ]
    return paths


def run(args: argparse.Namespace) -> int:
    """The command, on the dask engine of ``--scheduler`` / ``--dask`` if given."""
    with engine_scope(args):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    trials = _int(args.trials, "--trials", 1, MAX_TRIALS)
    seed = _int(args.seed, "--seed", 0, 2**31 - 1)
    errors = _errors(args.errors)
    if args.centroid_noise_px is not None:
        noise = float(args.centroid_noise_px)
        if not (0.0 <= noise <= 5.0):
            raise InputError(field="--centroid-noise-px", value=noise, expected="0–5 px")
        errors = dataclasses.replace(errors, centroid_noise_px=noise)
    noise = float(errors.centroid_noise_px)
    options = {
        "motion": not args.no_motion,
        "jerk": bool(args.jerk),
        "perturb_plan": not args.no_plan_perturbation,
        "centroid_noise_px": noise,
    }
    if args.faults is not None:
        return _faults(args, trials, seed)
    if args.out:
        check_out_dir(args.out)  # before the trials, not after minutes of them
    t0 = time.perf_counter()
    wrote = False
    if args.mode == "robot":
        workers = _int(args.workers, "--workers", 1, 64)
        robot_opts = {"out": args.out, "errors": errors, "workers": workers}
        if args.budget:
            robot_opts["ablation"] = True
        result = _robot(trials, seed, {**options, **robot_opts})
        wrote = bool(result.pop("_wrote", False))
        applied = [k for k in errors.to_dict() if k not in ("sources", "not_modelled")]
        result["errors"] = {**errors.to_dict(), "applied": applied}
    else:
        from navigation.sim.campaign import run_campaign

        def progress(i: int, n: int, res: Any) -> None:
            if args.json:
                return
            d = res.deviation
            text = (
                "no hole" if d is None else
                f"entry {d.entry * 1e3:.2f} mm, apex {d.apex * 1e3:.2f} mm, "
                f"angle {d.angle * 57.29578:.2f}°, depth {d.depth * 1e3:+.2f} mm"
            )  # fmt: skip
            print(f"trial {i + 1}/{n}: {text}", file=sys.stderr, flush=True)

        result = run_campaign(
            trials, seed, progress=progress, errors=errors, budget=args.budget, **options
        )
    result["mode"] = args.mode
    result["seconds"] = time.perf_counter() - t0
    if args.out and not wrote:
        paths = _write(args.out, result)
        if not args.json:
            for p in paths:
                print(f"wrote {p}")
    summary = {k: v for k, v in result.items() if k != "per_trial"}
    if args.json:
        emit_json(summary)
    else:
        print(f"{args.mode} campaign: {summary.get('trials')} trials, "
              f"{summary.get('seconds', 0.0):.1f} s")  # fmt: skip
        for key in SUMMARY:
            vals = [summary.get(f"{key}_{s}") for s in ("mean", "sd", "p95", "max")]
            if all(isinstance(v, (int, float)) for v in vals):
                print(f"  {key:10s} mean {vals[0]:6.3f}  sd {vals[1]:6.3f}  "
                      f"p95 {vals[2]:6.3f}  max {vals[3]:6.3f}")  # fmt: skip
        print(f"  depth-stop violations: {summary.get('depth_stop_violations')}")
        if "budget" in summary:
            print("  budget: " + json.dumps(jsonable(summary["budget"])))
    return 0
