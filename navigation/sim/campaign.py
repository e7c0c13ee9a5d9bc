"""Accuracy campaign of freehand navigated drilling: N randomized simulated sessions.

The counterpart of robot mode's campaign (``robot.sim.campaign``), measured the same way
(:func:`planning.outcome.measure_hole` on the true tip path, summarized by
:func:`planning.outcome.summarize`) so the two modes compare side by side.  Each trial is
seeded from ``(seed, trial)`` and draws

* a plan perturbed around the phantom's site-36 implant (entry moved up to ±2 mm along the
  ridge and ±0.5 mm across it, axis tilted up to 3°) and kept only when it passes the
  plan's safety check (nerve and root clearances);
* a world (camera noise seeds, the jaw's :meth:`~navigation.sim.patient_motion.PatientMotion
  .typical` motion when ``motion`` is on, optionally with a jerk);
* a surgeon (:meth:`~navigation.sim.hand.HandConfig.randomized`) and a start pose;
* its own calibration (pivots, digitization, registration) on tracked frames.

The result carries the summary keys, the error budget (tip calibration, registration at
the entry, displayed-tip error), per-trial figures and the wall time.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from navigation.sim.ablation import AblationRun, ablation
from navigation.sim.error_model import ABLATABLE, ErrorModel
from navigation.sim.freehand import FreehandConfig, FreehandResult, run_session
from navigation.sim.patient_motion import PatientMotion
from navigation.sim.world import SimWorld
from planning.errors import DentnavError, InputError, PlanError
from planning.outcome import summarize
from planning.phantom import Phantom, PhantomSpec, make_phantom
from planning.plan import Implant, ImplantPlan

#: Plan perturbation: along the ridge (ct y), across it (ct x) [m], axis tilt [rad].
MAX_SHIFT_ALONG = 2.0e-3
MAX_SHIFT_ACROSS = 0.5e-3
MAX_TILT = math.radians(3.0)
MAX_TRIALS = 10000
#: The campaign's phantom: the spread stent (PLM1..4, two on the buccal flange), whose layout
#: fixes the registration's rotation (:mod:`planning.phantom`; the demo keeps the paper's
#: narrow PLM1..3).
CAMPAIGN_PHANTOM = PhantomSpec(stent="spread", n_fiducials=4)


def perturbed_implant(plan: ImplantPlan, rng: np.random.Generator, tries: int = 100) -> Implant:
    """The plan's first implant moved and tilted at random (module docstring), accepted only
    when the modified plan passes its safety check."""
    base = plan.implant()
    axis = base.axis
    for _ in range(tries):
        entry = base.entry + np.array(
            [rng.uniform(-MAX_SHIFT_ACROSS, MAX_SHIFT_ACROSS),
             rng.uniform(-MAX_SHIFT_ALONG, MAX_SHIFT_ALONG), 0.0]
        )  # fmt: skip
        perp = np.cross(axis, rng.normal(size=3))
        perp /= np.linalg.norm(perp)
        tilt = MAX_TILT * math.sqrt(rng.uniform())
        a = math.cos(tilt) * axis + math.sin(tilt) * perp
        try:
            imp = Implant(base.site, entry, entry + a * base.length, base.diameter,
                          base.drill_depth, None, "campaign trial")  # fmt: skip
            if replace(plan, implants=(imp, *plan.implants[1:])).check().safe:
                return imp
        except PlanError:
            continue
    raise PlanError(
        field="plan", value=f"{tries} perturbed plans", expected="at least one safe perturbation"
    )


def configured(config: FreehandConfig, errors: ErrorModel | None) -> FreehandConfig:
    """``config`` with the camera rate, latency, its jitter, the seating error and the drill
    axis error of ``errors`` (unchanged without a model)."""
    if errors is None:
        return config
    cal = replace(
        config.calibration,
        camera_fps=errors.camera_fps,
        digitization_error=errors.digitization_error_mm * 1e-3,
        tool_axis_error=math.radians(errors.tool_axis_error_deg),
    )
    return replace(
        config,
        camera_fps=errors.camera_fps,
        latency=errors.latency_ms * 1e-3,
        latency_jitter=errors.latency_jitter_ms * 1e-3,
        calibration=cal,
    )


def trial_seed(seed: int, trial: int) -> int:
    """The seed of trial ``trial`` of a campaign seeded ``seed``."""
    return int(np.random.SeedSequence([int(seed), int(trial)]).generate_state(1)[0])


def run_trial(
    seed: int,
    trial: int,
    *,
    phantom: Phantom,
    motion: bool = True,
    jerk: bool = False,
    perturb_plan: bool = True,
    centroid_noise_px: float = 0.1,
    config: FreehandConfig | None = None,
    errors: ErrorModel | None = None,
) -> FreehandResult:
    """One randomized trial (module docstring); with ``errors`` the world and the session
    take their error sources from it (``centroid_noise_px`` is then ignored)."""
    s = trial_seed(seed, trial)
    rng = np.random.default_rng(s)
    cfg = configured(config or FreehandConfig(), errors)
    mot = PatientMotion.typical(s, jerk=jerk, duration=20.0) if motion else PatientMotion.still()
    world = SimWorld.default(s, mot, centroid_noise_px, phantom=phantom, errors=errors)
    if perturb_plan:
        world = world.with_plan(perturbed_implant(phantom.plan, rng))
    return run_session(world, cfg, seed=s)


def _budget(results: list[FreehandResult], trust: dict[str, float]) -> dict[str, float]:
    """The calibration figures, and the display error of :func:`_trust` under its old keys."""
    cal = [r.calibration for r in results]
    return {
        "tip_calibration_mm_mean": float(np.mean([c.tip_error for c in cal]) * 1e3),
        "registration_tre_mm_mean": float(np.mean([c.target_error for c in cal]) * 1e3),
        "fre_mm_mean": float(np.mean([c.registration.fre for c in cal]) * 1e3),
        "displayed_tip_error_mm_mean": trust["display_error_mm_mean"],
        "displayed_tip_error_mm_p95": trust["display_error_mm_p95"],
        "frames_lost": int(sum(r.frames_lost for r in results)),
    }


def _trust(results: list[FreehandResult]) -> dict[str, float]:
    """What the display claims against the truth: the displayed tip's error over all
    guidance frames, and how often the truth lies inside the predicted 95 % bound — at the
    entry per trial (``coverage_95``) and over all frames (``coverage_95_frames``)."""
    shown = np.concatenate([r.tracking_error() for r in results]) if results else np.zeros(0)
    entry = [c for c in (r.entry_covered() for r in results) if c is not None]
    frames = [r.coverage_95() for r in results]
    frames = [c for c in frames if not math.isnan(c)]
    return {
        "display_error_mm_mean": float(np.mean(shown) * 1e3) if len(shown) else math.nan,
        "display_error_mm_p95": float(np.percentile(shown, 95) * 1e3) if len(shown) else math.nan,
        "coverage_95": float(np.mean(entry)) if entry else math.nan,
        "coverage_95_frames": float(np.mean(frames)) if frames else math.nan,
    }


def _ablation(
    seed: int, trials: int, errors: ErrorModel, all_on: dict[str, Any], kw: dict[str, Any]
) -> dict[str, dict[str, float]]:
    """Each ablatable source off alone, then all off (:func:`navigation.sim.ablation.ablation`
    over the same seeds)."""

    def run(model: ErrorModel) -> AblationRun:
        runs = [run_trial(seed, i, errors=model, **kw) for i in range(trials)]
        return AblationRun([r.deviation for r in runs if r.deviation is not None], _trust(runs))

    return ablation(run, errors, all_on, ABLATABLE)


def run_campaign(
    trials: int,
    seed: int,
    *,
    motion: bool = True,
    jerk: bool = False,
    perturb_plan: bool = True,
    centroid_noise_px: float = 0.1,
    config: FreehandConfig | None = None,
    progress: Callable[[int, int, FreehandResult], None] | None = None,
    errors: ErrorModel | None = None,
    budget: bool = False,
) -> dict[str, Any]:
    """``trials`` freehand sessions seeded from ``seed``: the :func:`planning.outcome
    .summarize` keys (mm, degrees) plus ``mode`` = "freehand", ``failed`` (trials without
    a drilled hole), ``budget`` (error sources), the trust figures of :func:`_trust`,
    ``per_trial`` and ``seconds`` (wall time).  ``progress(i, trials, result)`` is called
    after each trial.  With ``errors`` the trials use that model (echoed in full as
    ``errors``); with ``budget`` too, the campaign is re-run with each source of
    :data:`~navigation.sim.error_model.ABLATABLE` off alone and with all off, and
    ``budget[source]`` gives what that source adds to the mean entry, apex, angle and depth
    errors (all on − it off; same seeds, so the difference is the source's, not chance's)."""
    if (
        isinstance(trials, bool)
        or not isinstance(trials, (int, np.integer))
        or not (1 <= trials <= MAX_TRIALS)
    ):
        raise InputError(field="trials", value=trials, expected=f"an integer 1–{MAX_TRIALS}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(field="seed", value=seed, expected="an integer ≥ 0")
    t0 = time.perf_counter()
    phantom = make_phantom(CAMPAIGN_PHANTOM)
    results: list[FreehandResult] = []
    per_trial: list[dict[str, Any]] = []
    kw = {"phantom": phantom, "motion": motion, "jerk": jerk, "perturb_plan": perturb_plan,
          "centroid_noise_px": centroid_noise_px, "config": config}  # fmt: skip
    if budget and errors is None:
        raise InputError(field="--budget", value=True, expected="an error model (--errors)")
    for i in range(int(trials)):
        res = run_trial(int(seed), i, errors=errors, **kw)
        results.append(res)
        row = {"trial": i, "seed": trial_seed(int(seed), i)}
        row.update(res.to_dict())
        per_trial.append(row)
        if progress is not None:
            progress(i, int(trials), res)
    done = [r for r in results if r.deviation is not None]
    if not done:
        raise DentnavError(f"no trial of {trials} drilled a hole (tracking never recovered?)")
    out: dict[str, Any] = {"mode": "freehand"}
    out.update(summarize([r.deviation for r in done if r.deviation is not None]))
    out["failed"] = len(results) - len(done)
    trust = _trust(results)
    out["budget"] = _budget(results, trust)
    out.update(trust)
    out["options"] = {
        "motion": motion, "jerk": jerk, "perturb_plan": perturb_plan,
        "centroid_noise_px": centroid_noise_px, "seed": int(seed),
    }  # fmt: skip
    if errors is not None:
        out["errors"] = errors.to_dict()
    if budget and errors is not None:
        out["budget"].update(_ablation(int(seed), int(trials), errors, out, kw))
    out["per_trial"] = per_trial
    out["seconds"] = time.perf_counter() - t0
    return out


__all__ = ["perturbed_implant", "run_campaign", "run_trial", "trial_seed"]
