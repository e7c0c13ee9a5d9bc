"""Accuracy campaign of robot-held drilling: N randomized closed-loop trials, measured from truth.

Each trial (:class:`robot.sim.closed_loop.ClosedLoopTrial`) is a fresh setup — its own camera
noise, hand-eye calibration, robot-tip registration and start pose — drilling one implant:

* **plan**: the phantom's site-36 implant perturbed within the safe region (entry moved up to
  ±2 mm along the ridge and ±0.5 mm across it on the crest, the axis tilted up to ±4° each
  way around the planned 5° buccal tilt), redrawn until :meth:`ImplantPlan.check` is safe;
* **start pose**: 2–4 cm from the pre-entry pose, 4–12° off the axis (random direction);
* **patient motion**: :meth:`PatientMotion.typical` (drift, breathing, wander) about a centre
  near the condyles, and in a fraction ``jerk`` of the trials a sudden jerk (0.5–1.5 mm in
  0.1–0.25 s) at a random time of the procedure (approach, align or drill);
* 1 kHz control, camera at 60 Hz with 20 ms latency, 0.1 px centroid noise.

Per trial the hole's entry, apex, angle and depth deviation (:func:`planning.outcome.measure_hole`
on the TRUE tip path in the jaw's ct frame) and the error budget
(:func:`robot.sim.budget.error_budget`); the summary has :func:`planning.outcome.summarize`'s
keys (``entry_mm_mean`` … ``depth_stop_violations``, ``trials``) plus ``completed``,
``budget`` (mean of each term), ``largest_error_source``, timings and the real-time factor,
and ``max_excursion_mm`` (per trial and the largest: the TRUE tip's distance off the planned
axis below the bone surface less the drill's radius, :mod:`robot.sim.excursion`) with
``excursion_violations`` (> 0.5 mm).

What the robot claims against the truth (:func:`guidance_summary`): ``display_error_mm_mean``
/ ``_p95`` — the tip the controller serves against the TRUE tip (PyBullet's link frames, the
drill as built) over all guidance frames of all trials; ``coverage_95`` — the fraction of
trials whose served-tip error at the entry lies inside the predicted 95 % ellipsoid
(:mod:`robot.served_uncertainty`); ``coverage_95_frames`` — the same over all frames (mean
over the trials).  With ``ablation`` the campaign is re-run on the same seeds with each error
source off alone, then all off (:func:`navigation.sim.ablation.ablation`: ``budget[source]``
= what it adds to the mean entry, apex, angle and depth errors).  Trials run over ``workers``
processes (:func:`run_trials`).
With ``out`` the JSON (with every trial) and a histogram PNG are written atomically.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from navigation.sim.ablation import ablation_models, budget_rows
from navigation.sim.error_model import ABLATABLE, ROBOT_ABLATABLE, ErrorModel
from navigation.sim.jaw_motion import Jerk
from navigation.sim.patient_motion import PatientMotion
from planning.atomic import atomic_write_bytes, atomic_write_json, jsonable
from planning.errors import DentnavError, FileAccessError, InputError
from planning.outcome import summarize
from planning.outcome_plot import histogram_png
from planning.plan import Implant
from planning.se3 import from_rotvec
from robot.sim.closed_loop import ClosedLoopTrial
from robot.sim.excursion import EXCURSION_LIMIT
from robot.sim.scene import SceneConfig
from robot.sim.trial_config import TrialConfig, TrialResult, trial_phantom

#: Centre of the jaw's rotations in the jaw frame [m] (toward the condyles).
MOTION_CENTER = (-0.07, 0.0, 0.03)
#: Default fraction of trials with a sudden jerk.
JERK_FRACTION = 0.2
#: Budget terms, in the order reported.
BUDGET_TERMS = ("tracking", "registration", "handeye", "control")


def perturbed_implant(base: Implant, plan_check: Callable[[Implant], bool], rng) -> Implant:
    """``base`` moved and tilted at random within the safe region (module docstring)."""
    # ct axes of the phantom: x across the ridge (buccal +), y along it, z up
    for _ in range(200):
        shift = np.array([rng.uniform(-0.5e-3, 0.5e-3), rng.uniform(-2e-3, 2e-3), 0.0])
        tilt = from_rotvec(
            (math.radians(rng.uniform(-4, 4)), math.radians(rng.uniform(-4, 4)), 0.0)
        )[:3, :3]
        imp = Implant.from_axis(
            base.site, base.entry + shift, tilt @ base.axis, base.length, base.diameter,
            base.drill_depth, "campaign perturbation",
        )  # fmt: skip
        if plan_check(imp):
            return imp
    raise InputError(field="plan perturbation", value="200 draws", expected="a safe plan")


def trial_configs(
    trials: int,
    seed: int,
    *,
    motion: bool = True,
    jerk: bool | float = JERK_FRACTION,
    perturb_plan: bool = True,
    centroid_noise_px: float = 0.1,
    drill_depth: float | None = None,
    **options: Any,
) -> list[TrialConfig]:
    """The campaign's randomized trial settings (module docstring), seeded by ``seed``.
    ``drill_depth`` [m] overrides the plan's drilling depth (quick runs)."""
    if not (isinstance(trials, int) and trials >= 1):
        raise InputError(field="trials", value=trials, expected="an integer ≥ 1")
    frac = float(jerk) if not isinstance(jerk, bool) else (1.0 if jerk else 0.0)
    if not 0.0 <= frac <= 1.0:
        raise InputError(field="jerk", value=jerk, expected="a bool or a fraction 0–1")
    phantom = trial_phantom(int(options.get("fiducials", 6)))
    plan = phantom.plan
    base = plan.implant()
    if drill_depth is not None:
        base = Implant.from_axis(
            base.site, base.entry, base.axis, base.length, base.diameter, float(drill_depth)
        )

    def safe(imp: Implant) -> bool:
        return dataclasses.replace(plan, implants=(imp,)).check().safe

    scene_opts = {k: options.pop(k) for k in ("fps", "latency", "stray") if k in options}
    scene = SceneConfig(centroid_noise_px=centroid_noise_px, **scene_opts)
    out = []
    for i in range(trials):
        rng = np.random.default_rng([seed, i, 0xCA4])
        s = int(rng.integers(2**31 - 1))
        imp = perturbed_implant(base, safe, rng) if perturb_plan else base
        mot = None
        if motion:
            mot = PatientMotion.typical(s, center=MOTION_CENTER)
        jerk_at = None
        if rng.uniform() < frac:
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
            t_jerk = float(rng.uniform(0.3, 6.0))
            disp = d * rng.uniform(0.5e-3, 1.5e-3)
            jerk_at = Jerk(t_jerk, tuple(disp), duration=float(rng.uniform(0.1, 0.25)))
        out.append(
            TrialConfig(
                seed=s,
                implant=imp,
                motion=mot,
                scene=scene,
                start_angle=math.radians(rng.uniform(4.0, 12.0)),
                start_distance=float(rng.uniform(0.02, 0.04)),
                jerk=jerk_at,
                **options,
            )
        )
    return out


def _run_one(cfg: TrialConfig) -> TrialResult | str:
    """One trial, or the text of its refusal (reachability, calibration)."""
    try:
        return ClosedLoopTrial(cfg).run()
    except DentnavError as exc:
        return str(exc)


def run_trials(
    configs: Sequence[TrialConfig], workers: int = 1
) -> list[tuple[int, TrialResult | str]]:
    """``(index, result or refusal text)`` of each trial, in completion order, over ``workers``
    processes (``robot.sim.parallel.map_trials`` when that runner exists; the results do not
    depend on the worker count: each trial is seeded by its config)."""
    if not (isinstance(workers, int) and 1 <= workers <= 64):
        raise InputError(field="workers", value=workers, expected="an integer 1–64")
    try:
        from robot.sim.parallel import map_trials  # the project's runner (processes, dask)
    except ImportError:
        if workers == 1 or len(configs) <= 1:
            return [(i, _run_one(c)) for i, c in enumerate(configs)]
        with ProcessPoolExecutor(min(workers, len(configs))) as ex:
            return list(enumerate(ex.map(_run_one, configs)))
    return list(enumerate(map_trials(_run_one, configs, workers)))


def guidance_summary(results: Sequence[TrialResult]) -> dict[str, Any]:
    """The served tip against the truth over all trials (module docstring; mm), and the
    camera–robot clock offset estimated from each approach against the true one (ms)."""
    g = [r.guidance for r in results if r.guidance]
    errs = np.concatenate([np.asarray(x.get("errors_mm", []), float) for x in g]) if g else []
    entry = [x["entry_covered"] for x in g if x.get("entry_covered") is not None]
    frames = [x["coverage_95_frames"] for x in g if not math.isnan(x["coverage_95_frames"])]
    pred = [x["predicted_rms_mm_mean"] for x in g if not math.isnan(x["predicted_rms_mm_mean"])]
    clocks = [x["clock_offset"] for x in g if x.get("clock_offset", {}).get("observable")]
    clock = {}
    if clocks:  # the estimate from the approach against the scene's true offset (ms)
        clock = {
            "true_ms": float(np.mean([c["true_ms"] for c in clocks])),
            "estimate_ms_mean": float(np.mean([c["offset_ms"] for c in clocks])),
            "sigma_ms_mean": float(np.mean([c["sigma_ms"] for c in clocks])),
            "trials": len(clocks),
        }
    return {
        "clock_offset": clock,
        "display_error_mm_mean": float(np.mean(errs)) if len(errs) else math.nan,
        "display_error_mm_p95": float(np.percentile(errs, 95)) if len(errs) else math.nan,
        "coverage_95": float(np.mean(entry)) if entry else math.nan,
        "coverage_95_frames": float(np.mean(frames)) if frames else math.nan,
        "predicted_rms_mm_mean": float(np.mean(pred)) if pred else math.nan,
        "guidance_frames": len(errs),
    }


def _trial_dict(i: int, cfg: TrialConfig, res: TrialResult) -> dict[str, Any]:
    d = res.to_dict()
    if d.get("guidance"):
        d["guidance"] = {k: v for k, v in d["guidance"].items() if k != "errors_mm"}
    d["trial"] = i
    d["seed"] = cfg.seed
    d["jerk"] = None if cfg.jerk is None else {
        "t_s": cfg.jerk.t0, "displacement_mm": [v * 1e3 for v in cfg.jerk.displacement],
        "duration_s": cfg.jerk.duration,
    }  # fmt: skip
    return d


def run_campaign(
    trials: int = 50,
    seed: int = 1,
    *,
    out: str | Path | None = None,
    progress: Callable[[int, int, TrialResult], None] | None = None,
    progress_bar: bool | None = None,
    ablation: bool = False,
    workers: int = 1,
    **options: Any,
) -> dict[str, Any]:
    """Run ``trials`` randomized trials (module docstring); options: ``motion`` (bool),
    ``jerk`` (bool or fraction of trials, default 0.2), ``perturb_plan`` (bool),
    ``centroid_noise_px``, ``fps``, ``latency``, ``stray`` and any
    :class:`~robot.sim.closed_loop.TrialConfig` field.  Returns the summary with ``per_trial``.

    ``progress`` is called after each trial; ``progress_bar`` shows a tqdm bar on stderr
    (``None``: only when stderr is a terminal; stdout is never written).  ``ablation``: the
    error budget's ablation (module docstring; needs ``errors``); ``workers``: processes."""
    errors = options.get("errors")
    if ablation and not isinstance(errors, ErrorModel):
        raise InputError(field="--budget", value=True, expected="an error model (--errors)")
    configs = trial_configs(trials, seed, **options)
    t0 = time.perf_counter()
    rows, devs, results = [], [], []
    bar = tqdm(
        total=len(configs), desc="robot trials", unit="trial", file=sys.stderr,
        disable=None if progress_bar is None else not progress_bar, dynamic_ncols=True,
    )  # fmt: skip
    with bar:
        for i, res in sorted(run_trials(configs, workers), key=lambda x: x[0]):
            cfg = configs[i]
            if isinstance(res, str):  # a refused setup (reachability, calibration)
                rows.append({"trial": i, "seed": cfg.seed, "error": res, "deviation": None})
                bar.update()
                continue
            results.append(res)
            rows.append(_trial_dict(i, cfg, res))
            if res.deviation is not None:
                devs.append(res.deviation)
            bar.update()
            bar.set_postfix_str("completed" if res.completed else res.final_state)
            if progress is not None:
                progress(i, len(configs), res)
    summary: dict[str, Any] = summarize(devs) if devs else {"depth_stop_violations": 0}
    summary["trials"] = trials
    summary["measured"] = len(devs)
    summary["completed"] = sum(r.completed for r in results)
    summary["refused"] = sum(1 for r in rows if "error" in r)
    summary["retries"] = sum(r.retries for r in results)
    summary["jerk_trials"] = sum(1 for c in configs if c.jerk is not None)
    summary["faults"] = sum(len(r.faults) for r in results)
    exc = [r.max_excursion_mm for r in results if r.max_excursion_mm is not None]
    summary["max_excursion_mm"] = max(exc) if exc else None  # sideways in bone (truth)
    summary["excursion_violations"] = sum(e > EXCURSION_LIMIT * 1e3 for e in exc)
    tips = [r.tip for r in results if r.tip]
    if tips:  # the drill's calibration and the optical / kinematic cross-check (mm)
        summary["tip"] = {
            k: float(np.mean([abs(t[k]) for t in tips]))
            for k in ("verify_axial_mm", "verify_lateral_mm", "design_axial_mm", "pivot_gap_mm")
        }
        checks = [t["cross_check"] for t in tips if "cross_check" in t]
        for k in ("discrepancy_mm_mean", "discrepancy_mm_max", "correction_mm"):
            summary["tip"][f"cross_check_{k}"] = float(np.mean([c[k] for c in checks]))
    budget: dict[str, float] = {}
    for key in {k for r in results for k in r.budget}:
        vals = [r.budget[key] for r in results if key in r.budget]
        budget[key] = float(np.mean(vals))
    summary["budget"] = dict(sorted(budget.items()))
    # rank the sources by their mean entry + apex contribution
    score = {
        t: budget.get(f"{t}_entry_mm", 0.0) + budget.get(f"{t}_apex_mm", 0.0) for t in BUDGET_TERMS
    }
    summary["budget_ranking"] = sorted(score, key=score.get, reverse=True) if budget else []
    summary["largest_error_source"] = summary["budget_ranking"][0] if budget else None
    summary.update(guidance_summary(results))
    if ablation and devs:  # every model's trials at once, over the workers
        models = ablation_models(errors, (*ABLATABLE, *ROBOT_ABLATABLE))
        jobs = [
            (name, cfg)
            for name, m in models.items()
            for cfg in trial_configs(trials, seed, **{**options, "errors": m})
        ]
        done = run_trials([cfg for _, cfg in jobs], workers)
        holes: dict[str, list[Any]] = {name: [] for name in models}
        ran: dict[str, list[TrialResult]] = {name: [] for name in models}
        for i, r in done:
            if not isinstance(r, str):
                ran[jobs[i][0]].append(r)
                if r.deviation is not None:
                    holes[jobs[i][0]].append(r.deviation)
        trust = {name: guidance_summary(rs) for name, rs in ran.items()}
        summary["budget"].update(budget_rows(holes, summary, trust))
    sim = sum(r.sim_time for r in results)
    loop_wall = sum(r.loop_wall_time for r in results)
    summary["sim_seconds"] = sim
    summary["loop_wall_seconds"] = loop_wall
    summary["realtime_factor"] = sim / loop_wall if loop_wall > 0 else math.nan
    summary["tick_us_median"] = (
        float(np.median([r.tick_us_median for r in results])) if results else math.nan
    )
    summary["wall_seconds"] = time.perf_counter() - t0
    summary["per_trial"] = rows
    if out is not None:
        write_campaign(out, summary)
    return summary


def write_campaign(out: str | Path, summary: dict[str, Any]) -> list[Path]:
    """``campaign_robot.json`` and ``campaign_robot_hist.png`` in ``out`` (atomic)."""
    d = Path(out)
    if d.exists() and not d.is_dir():
        raise FileAccessError(field="out", value=str(d), expected="a directory")
    d.mkdir(parents=True, exist_ok=True)
    title = (
        f"dentnav robot campaign — {summary.get('trials')} trials, "
        f"{summary.get('depth_stop_violations')} depth-stop violations"
    )
    return [
        atomic_write_json(d / "campaign_robot.json", jsonable(summary)),
        atomic_write_bytes(d / "campaign_robot_hist.png", histogram_png(summary, title)),
    ]


__all__ = [
    "BUDGET_TERMS",
    "JERK_FRACTION",
    "MOTION_CENTER",
    "guidance_summary",
    "perturbed_implant",
    "run_campaign",
    "run_trials",
    "trial_configs",
    "write_campaign",
]
