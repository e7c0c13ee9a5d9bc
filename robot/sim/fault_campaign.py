"""Fault campaign of robot-held drilling: seeded fault scenarios in the closed loop, from truth.

Each scenario is one short closed-loop trial (:class:`robot.sim.closed_loop.ClosedLoopTrial`:
a shallow 4 mm hole, a fast feed, a drifting jaw) with one fault injected once the bur is
:data:`ONSET_DEPTH` into bone:

- ``camera_bump`` — the camera's TRUE pose steps (``angle_deg`` about a random axis,
  ``shift_mm`` in a random direction);
- ``deviation`` — the tracked axis jumps ``shift_mm`` sideways (a wrong estimate, as a
  bump or a registration jump gives): the supervisor retracts on the lateral deviation, and
  the retract must leave straight out of the hole the bur is in;
- ``axial_jerk`` — the jaw jerks ``shift_mm`` along the drilling axis, onto the drill;
- ``solver`` — ``ticks`` failed QP solves in a row;
- ``dropout`` — both markers occluded for ``duration`` s;
- ``missed_frame`` — one frame of both markers lost (a stray burst / a blink).

Per scenario, from the truth: ``detected`` and ``reaction_ms`` (onset → the first hold or
fault retract; for an axial jerk also a feed pause; a ``missed_frame`` should not be
"detected": one lost frame is within the stale time), ``sideways_mm`` (the TRUE tip's largest distance, while below the bone surface, from
the line of the drill's axis at the onset: sideways travel in bone), ``max_excursion_mm`` (the
TRUE tip's distance off the planned axis while below the bone surface, less the drill's radius:
:mod:`robot.sim.excursion`), ``overshoot_mm`` = ``max_overshoot_mm`` (TRUE depth past the
plan), ``peak_accel_ratio`` (the largest commanded joint acceleration over its limit),
``peak_force_n`` (the flange sensor's largest axial force seen by the monitor), ``outcome``:
``completed`` (done at depth), ``held`` (the arm still, waiting for the operator or a
re-registration), ``aborted_safely`` (retracted, out of bone) or ``unsafe`` (sideways or
excursion > 0.5 mm, overshoot > 0.2 mm, or a velocity step beyond the acceleration limit).
The scenes are rigid (no error model) but drilled under the drilling model's forces, which the
flange's force/torque sensor reads (:mod:`robot.sim.ft_sensor`).
Scenarios run in parallel over processes; each is seeded by its index, so the results do not
depend on the worker count.  ``python -m robot.sim.fault_campaign --trials N --workers W``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from typing import Any

import numpy as np

from navigation.sim.freehand import Occlusion
from navigation.sim.jaw_motion import Jerk
from navigation.sim.patient_motion import PatientMotion
from planning.errors import DentnavError, InputError
from planning.plan import Implant
from planning.se3 import from_rotvec, invert
from planning.trajectory import FeedLimits
from robot.sim.closed_loop import ClosedLoopTrial
from robot.sim.excursion import EXCURSION_LIMIT, ExcursionMeter
from robot.sim.trial_config import TrialConfig, trial_phantom
from robot.supervisor import Cause, State, SupervisorLimits

FAULTS = ("camera_bump", "deviation", "axial_jerk", "solver", "dropout", "missed_frame")
ONSET_DEPTH = 1.5e-3  # [m] into bone when the fault starts
DEPTH = 4e-3  # [m] the scenarios' hole
SIDEWAYS_LIMIT = 0.5e-3  # [m]
OVERSHOOT_LIMIT = 0.2e-3  # [m]
_FAST = FeedLimits(6e-3, 60e-3, 600e-3, 20e-3, 200e-3, 2000e-3)
_DRIFT = PatientMotion(
    drift_velocity=(4e-5, -3e-5, 1e-5), breathing_amplitude=(0.0, 5e-5, 1e-4),
    breathing_frequency=0.3, center=(-0.07, 0.0, 0.03),
)  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Scenario:
    """One fault: its kind, the trial's seed and the fault's parameters (SI units inside;
    ``params`` keys name their unit)."""

    index: int
    fault: str
    seed: int
    params: dict[str, float]


def draw_scenarios(n: int, seed: int, faults: tuple[str, ...] = FAULTS) -> list[Scenario]:
    """``n`` scenarios cycling through ``faults``, parameters drawn from ``seed``.

    Raises:
        InputError: an unknown fault or ``n`` < 1.
    """
    bad = [f for f in faults if f not in FAULTS]
    if bad or not faults:
        raise InputError(field="faults", value=bad or faults, expected=f"some of {FAULTS}")
    if not (isinstance(n, int) and n >= 1):
        raise InputError(field="trials", value=n, expected="an integer ≥ 1")
    out = []
    for i in range(n):
        rng = np.random.default_rng([seed, i])
        kind = faults[i % len(faults)]
        p: dict[str, float] = {}
        if kind == "camera_bump":
            p = {"angle_deg": float(rng.uniform(0.05, 1.0)), "shift_mm": float(rng.uniform(0.3, 5))}
        elif kind == "deviation":
            p = {"shift_mm": float(rng.uniform(0.8, 5.0))}
        elif kind == "axial_jerk":
            mm = float(rng.uniform(1.0, 5.0))
            p = {"shift_mm": mm, "duration": max(mm * 1e-3 / 0.08 * 1.6, 0.03)}  # ≤ 80 mm/s peak
        elif kind == "solver":
            p = {"ticks": float(rng.integers(1, 40))}
        elif kind == "dropout":
            p = {"duration": float(rng.uniform(0.05, 2.0))}
        out.append(Scenario(i, kind, int(rng.integers(0, 2**31)), p))
    return out


def _config(seed: int) -> TrialConfig:
    imp = trial_phantom(4).plan.implant()
    implant = Implant.from_axis(imp.site, imp.entry, imp.axis, imp.length, imp.diameter, DEPTH)
    return TrialConfig(
        seed=seed, implant=implant, motion=_DRIFT, feed=_FAST, standoff=3e-3,
        start_distance=0.015, handeye_poses=10, handeye_frames=3, registration_frames=10,
        fiducials=4, max_time=6.0, budget=False, supervisor=SupervisorLimits(dwell_time=0.1),
    )  # fmt: skip


class _FailingSolve:
    def __init__(self, ctrl: Any) -> None:
        self.real, self.left = ctrl._osqp, 0

    def __call__(self) -> tuple[int, int, Any]:
        if self.left > 0:
            self.left -= 1
            return 3, 0, None  # primal infeasible
        return self.real()


def _inject(trial: ClosedLoopTrial, sc: Scenario, T_base_path: np.ndarray, rng) -> None:
    """Start the scenario's fault now."""
    world, p, t = trial.scene.world, sc.params, trial.scene.world.t
    if sc.fault == "camera_bump":
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        shift = rng.normal(size=3)
        shift *= p["shift_mm"] * 1e-3 / np.linalg.norm(shift)
        T = trial.scene.T_base_cam @ from_rotvec(axis * math.radians(p["angle_deg"]))
        T[:3, 3] += shift
        trial.scene.feed.T_cam_base = invert(T)
    elif sc.fault == "deviation":  # the tracked axis jumps sideways (a wrong estimate)
        chain = trial.tracked.chain
        chain.T_patient_path = chain.T_patient_path.copy()
        chain.T_patient_path[:3, 3] += chain.T_patient_path[:3, 0] * p["shift_mm"] * 1e-3
    elif sc.fault == "axial_jerk":  # the jaw jerks along the axis, onto the drill
        R_world_base = invert(world.layout.T_base_jaw)[:3, :3]  # base → the jaw's world
        disp = R_world_base @ -T_base_path[:3, 2] * p["shift_mm"] * 1e-3
        world.jaw_motion = _Superposed(world.jaw_motion, Jerk(t, disp, duration=p["duration"]))
    elif sc.fault == "solver":
        ctrl = trial.loop.qp.controller
        flaky = _FailingSolve(ctrl)
        flaky.left = int(p["ticks"])
        ctrl._osqp = flaky
    elif sc.fault == "dropout":
        for role in ("tool", "patient"):
            trial.scene.feed.occlusions.append(Occlusion(t, t + p["duration"], role))
    elif sc.fault == "missed_frame":
        for role in ("tool", "patient"):
            trial.scene.feed.occlusions.append(Occlusion(t, t + trial.scene.feed.period, role))


class _Superposed:
    """A jaw motion plus a jerk (translations added; the base motion's rotation kept)."""

    def __init__(self, base: Any, jerk: Jerk) -> None:
        self.base, self.jerk = base, jerk

    def T_world_jaw(self, t: float) -> np.ndarray:
        T = np.array(self.base.T_world_jaw(t), dtype=float)
        T[:3, 3] += np.asarray(self.jerk.displacement) * self.jerk.ramp(t)
        return T

    def __getattr__(self, name: str) -> Any:
        return getattr(self.base, name)


def run_scenario(sc: Scenario) -> dict[str, Any]:
    """One scenario (module docstring) → its figures (mm, ms)."""
    trial = ClosedLoopTrial(_config(sc.seed))
    rng = np.random.default_rng([sc.seed, 7])
    try:
        try:
            trial.prepare()
        except DentnavError as exc:  # the set-up refused (an unreachable start pose)
            return {"index": sc.index, "fault": _fault(sc), "seed": sc.seed,
                    "started": False, "setup_error": str(exc)}  # fmt: skip
        world, sup, model = trial.scene.world, trial.supervisor, trial.model
        T_jaw_path = trial.scene.T_jaw_ct @ trial.implant.T_ct_path
        a_dt = model.a_max * world.dt
        onset = line = None
        pauses0 = 0
        n_tr = 0
        sideways = overshoot = peak = 0.0
        meter = ExcursionMeter()
        prev = np.zeros(model.nv)
        for _ in range(round(trial.config.max_time / world.dt)):
            T_base_path = world.T_base_jaw @ T_jaw_path  # TRUE planned axis now
            lg = trial.tick()
            if onset is not None:  # the commanded acceleration after the onset
                peak = max(peak, float(np.max(np.abs(lg.dq - prev) / a_dt)))
            prev = lg.dq
            p_tip = world.link_pose("tip")[:3, 3]
            tip = (invert(T_base_path) @ np.append(p_tip, 1.0))[:3]  # in the TRUE path frame
            overshoot = max(overshoot, tip[2] - trial.planned_depth)
            meter.add(tip)
            if onset is None and lg.state is State.DRILL and tip[2] > ONSET_DEPTH:
                onset, n_tr = world.t, len(sup.transitions)
                z = model.R_tip[:, 2]
                line = (invert(T_base_path)[:3, :3] @ z, tip.copy())  # the drill axis, path frame
                pauses0 = trial.loop.pauses
                _inject(trial, sc, T_base_path, rng)
            if line is not None and tip[2] > 0:
                u, o = line
                r = tip - o
                sideways = max(sideways, float(np.linalg.norm(r - (r @ u) * u)))
            if sup.state in (State.DONE, State.FAULT):
                break
            if sup.state is State.HOLD and onset is not None and world.t - onset > 1.5:
                break  # held still (a latched monitor): waiting for the operator
        react = next(
            (tr.t - onset for tr in sup.transitions[n_tr:]
             if tr.to_state is State.HOLD or (tr.to_state is State.RETRACT
                                              and tr.reason.cause is not Cause.DWELL_COMPLETE)),
            None,
        ) if onset is not None else None  # fmt: skip
        depth_now = tip[2]
        if sup.state is State.DONE and sup.abort_reason is None:
            outcome = "completed"
        elif sup.state is State.DONE:
            outcome = "aborted_safely"
        else:
            outcome = "held" if depth_now > 0 else "aborted_safely"
        exc = meter.value
        unsafe = (
            sideways > SIDEWAYS_LIMIT or exc > EXCURSION_LIMIT or overshoot > OVERSHOOT_LIMIT
            or peak > 1.0 + 1e-6
        )  # fmt: skip
        fm = trial.session.force if trial.session is not None else None
        return {
            "index": sc.index, "fault": _fault(sc), "seed": sc.seed,
            "started": onset is not None,
            "detected": bool(react is not None or (onset is not None and trial.loop.pauses > pauses0)),
            "reaction_ms": None if react is None else round(float(react) * 1e3, 1),
            "sideways_mm": round(float(sideways) * 1e3, 4), "overshoot_mm": round(float(overshoot) * 1e3, 4),
            "max_overshoot_mm": round(max(float(overshoot), 0.0) * 1e3, 4),
            "max_excursion_mm": round(exc * 1e3, 4),
            "peak_force_n": None if fm is None else round(fm.peak_axial, 2),
            "peak_accel_ratio": round(peak, 3), "final_state": sup.state.value,
            "outcome": "unsafe" if unsafe else outcome,
            "causes": [tr.cause for tr in sup.transitions[n_tr:]],
        }  # fmt: skip
    finally:
        trial.close()


def run_fault_campaign(
    trials: int, seed: int = 0, faults: tuple[str, ...] = FAULTS, workers: int | None = 1
) -> dict[str, Any]:
    """Draw and run the scenarios and summarise them: over ``workers`` processes (``None``:
    all cores), or the engine of a :func:`robot.sim.parallel.use_engine` block (a dask
    cluster); the results, in scenario order, do not depend on where they ran."""
    from robot.sim.parallel import map_trials

    scenarios = draw_scenarios(trials, seed, faults)
    results = map_trials(run_scenario, scenarios, workers)
    return {"summary": summarize_faults(results), "trials": results}


def _fault(sc: Scenario) -> dict[str, Any]:
    """A trial's ``fault``: its type and its drawn parameters."""
    return {"type": sc.fault, **sc.params}


def summarize_faults(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Totals over the scenarios that started (a refused set-up is counted apart) and per
    fault kind."""
    refused = sum(not r["started"] for r in results)
    results = [r for r in results if r["started"]]
    react = [r["reaction_ms"] for r in results if r["reaction_ms"] is not None]
    per = {}
    for kind in dict.fromkeys(r["fault"]["type"] for r in results):
        rs = [r for r in results if r["fault"]["type"] == kind]
        per[kind] = {
            "trials": len(rs),
            "detected": sum(r["detected"] for r in rs),
            "max_sideways_mm": max(r["sideways_mm"] for r in rs),
            "max_overshoot_mm": max(r["overshoot_mm"] for r in rs),
            "max_excursion_mm": max(r["max_excursion_mm"] for r in rs),
            "max_peak_accel_ratio": max(r["peak_accel_ratio"] for r in rs),
            "outcomes": {o: sum(r["outcome"] == o for r in rs) for o in
                         dict.fromkeys(r["outcome"] for r in rs)},
        }  # fmt: skip
    return {
        "trials": len(results),
        "setup_refused": refused,
        "unsafe_trials": int(sum(r["outcome"] == "unsafe" for r in results)),
        "sideways_violations": int(sum(r["sideways_mm"] > SIDEWAYS_LIMIT * 1e3 for r in results)),
        "depth_stop_violations": int(
            sum(r["overshoot_mm"] > OVERSHOOT_LIMIT * 1e3 for r in results)
        ),
        "excursion_violations": int(
            sum(r["max_excursion_mm"] > EXCURSION_LIMIT * 1e3 for r in results)
        ),
        "max_sideways_mm": max((r["sideways_mm"] for r in results), default=0.0),
        "max_excursion_mm": max((r["max_excursion_mm"] for r in results), default=0.0),
        "max_overshoot_mm": max((r["overshoot_mm"] for r in results), default=0.0),
        "reaction_ms_p95": float(np.percentile(react, 95)) if react else None,
        "per_fault": per,
    }


def main(argv: list[str] | None = None) -> int:
    """``python -m robot.sim.fault_campaign --trials N --seed S --workers W [--faults a,b]``."""
    ap = argparse.ArgumentParser(prog="python -m robot.sim.fault_campaign")
    ap.add_argument("--trials", type=int, default=12)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--faults", default=",".join(FAULTS))
    ap.add_argument("--json", action="store_true", help="every trial, not only the summary")
    a = ap.parse_args(argv)
    out = run_fault_campaign(a.trials, a.seed, tuple(a.faults.split(",")), a.workers)
    json.dump(out if a.json else out["summary"], sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
