"""Fault campaign of robot-held drilling: seeded fault scenarios in the closed loop, from truth.

Each scenario is one short closed-loop trial (:class:`robot.sim.closed_loop.ClosedLoopTrial`:
a shallow 4 mm hole, a fast feed, a drifting jaw) with one fault of
:data:`robot.sim.fault_inject.FAULTS` (drawn and injected by :mod:`robot.sim.fault_inject`)
started once the bur is :data:`ONSET_DEPTH` into bone.

A latched monitor's hold (a camera bump) is ended as the issue asks — the arm does not move
again until the camera is re-registered to the base: the simulated operator notices it
(:data:`OPERATOR_DELAY`), holds (:meth:`robot.supervisor.Supervisor.hold`), re-registers the
camera from :data:`REREGISTER_FRAMES` frames of the arm at rest
(:meth:`robot.tracked_axis.TrackedAxis.camera_from_frames`: the hand-eye ``T_flange_tool``
with each frame's flange, no motion with the bur in bone) and acknowledges
(:meth:`~robot.supervisor.Supervisor.release`); the supervisor then resumes only once the
tracked axis has settled and agrees with the drill's own axis, or retracts along the drill's
axis.  The operator has the supervisor's ``monitor_retract_after`` (5 s) for it while the bur
is in bone (then the supervisor retracts on its own); the simulated one needs
:data:`OPERATOR_DELAY` + :data:`REREGISTER_FRAMES` frames (~0.7 s at 60 Hz), reported per
scenario as ``reregister_s`` (the monitor's hold → the release).  A run still not done at the
trial's end is aborted by the simulated operator (a retract along the drill's axis,
:data:`ABORT_TIME` to complete it).

Per scenario, from the truth: ``detected`` and ``reaction_ms`` (onset → the first hold, fault
retract or feed pause — the feed stops at the first missed or late frame, the arm holds at the
stale threshold; for a jerk also the pause on the patient's motion; for a stray burst or an
LED occlusion, whose effect is intermittent, from the exposure of the first frame that lost a
marker to it), ``sideways_mm`` (the TRUE
tip's largest distance, while below the bone surface, from the line of the drill's axis at the
onset: sideways travel in bone), ``max_excursion_mm`` (the TRUE tip's distance off the planned
axis while below the bone surface, less the drill's radius: :mod:`robot.sim.excursion`),
``overshoot_mm`` = ``max_overshoot_mm`` (TRUE depth past the plan), ``peak_accel_ratio`` (the
largest commanded joint acceleration over its limit), ``peak_force_n`` (the flange sensor's
largest axial force seen by the monitor), ``reaction_goal_ms`` (the scene's frame period +
latency + 10 ms) and ``outcome``: ``completed`` (done at depth), ``aborted_safely`` (retracted:
the TRUE tip out of bone, the arm still) or ``unsafe`` (sideways or excursion > 0.5 mm,
overshoot > 0.2 mm, a velocity step beyond the acceleration limit, or the bur left in bone).
The scenes are rigid (no error model) but drilled under the drilling model's forces, which the
flange's force/torque sensor reads (:mod:`robot.sim.ft_sensor`).

Per jerk (``jerk``, ``axial_jerk``) also the **physics lower bound** of what any reaction
allows (:mod:`robot.sim.excursion_bound`, its formula and parameters there): computed at the
onset from the scenario (the jerk's displacement and ramp, the bur's depth), the sensors'
documented limits (the force/torque sensor's noise, rate and latency, the camera's latency),
the wall's model and the arm's joint limits through its Jacobian there — never from the
trial's outcome: ``min_excursion_bound_mm`` (the excursion's), ``min_sideways_bound_mm``
(``sideways_mm``'s), ``lift_only_bound_mm`` and ``lift_only_sideways_bound_mm`` (the same
when the bur only lifts out, no following), ``bound_detect_ms`` and ``bound_detected_by`` (the fastest detection: ``force`` or
``camera``); zero / ``None`` for a fault that does not move the jaw.  The totals count
``unsafe_beyond_reach``: the unsafe trials whose bound already breaks a limit (excursion or
sideways > 0.5 mm) — beyond any reaction's reach — beside ``unsafe_trials``.
Scenarios run in parallel over processes; each is seeded by its index, so the results do not
depend on the worker count.  ``python -m robot.sim.fault_campaign --trials N --workers W``.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from navigation.sim.patient_motion import PatientMotion
from planning.errors import DentnavError
from planning.outcome import DEPTH_STOP_TOLERANCE
from planning.plan import Implant
from planning.se3 import invert
from planning.trajectory import FeedLimits
from robot.pose_feed import usable
from robot.sim.closed_loop import ClosedLoopTrial
from robot.sim.excursion import EXCURSION_LIMIT, ExcursionMeter
from robot.sim.excursion_bound import bound_keys, scenario_bound
from robot.sim.fault_inject import FAULTS, Scenario, draw_scenarios, inject
from robot.sim.trial_config import TrialConfig, trial_phantom
from robot.supervisor import Cause, State, SupervisorLimits

ONSET_DEPTH = 1.5e-3  # [m] into bone when the fault starts
DEPTH = 4e-3  # [m] the scenarios' hole
SIDEWAYS_LIMIT = 0.5e-3  # [m]
OVERSHOOT_LIMIT = DEPTH_STOP_TOLERANCE  # [m] one definition with the accuracy campaign
#: The simulated operator notices a latched monitor's hold after this long [s] and
#: re-registers the camera from this many frames of the arm at rest.
OPERATOR_DELAY = 0.2
REREGISTER_FRAMES = 30
#: A run still not done at the trial's end: the simulated operator aborts; the retract then
#: has this long [s].
ABORT_TIME = 3.0
#: The reaction goal's margin over one frame period + latency [s] (issue 14).
REACTION_MARGIN = 10e-3
#: After done / fault, the arm brakes within its acceleration limits: this long [s] at most.
SETTLE_TIME = 0.5
#: Faults whose effect on the frames is intermittent: their reaction counts from the exposure
#: of the first frame that lost a marker to them (a stray burst may cost nothing for 0.3 s).
_INTERMITTENT = ("stray_burst", "led_occlusion")
_FAST = FeedLimits(6e-3, 60e-3, 600e-3, 20e-3, 200e-3, 2000e-3)
_DRIFT = PatientMotion(
    drift_velocity=(4e-5, -3e-5, 1e-5), breathing_amplitude=(0.0, 5e-5, 1e-4),
    breathing_frequency=0.3, center=(-0.07, 0.0, 0.03),
)  # fmt: skip


def _config(seed: int) -> TrialConfig:
    imp = trial_phantom(4).plan.implant()
    implant = Implant.from_axis(imp.site, imp.entry, imp.axis, imp.length, imp.diameter, DEPTH)
    return TrialConfig(
        seed=seed, implant=implant, motion=_DRIFT, feed=_FAST, standoff=3e-3,
        start_distance=0.015, handeye_poses=10, handeye_frames=3, registration_frames=10,
        fiducials=4, max_time=6.0, budget=False, supervisor=SupervisorLimits(dwell_time=0.1),
    )  # fmt: skip


class _Operator:
    """The simulated operator of a latched monitor's hold (module docstring)."""

    def __init__(self) -> None:
        self.frames: list[Any] = []
        self.phase = "watching"  # → "registering" → "done"
        self._seen = 0
        self.reregistered_at: float | None = None
        self.held_at: float | None = None  # the latched monitor's hold began

    def tick(self, trial: ClosedLoopTrial, t: float) -> None:
        sup, tracked = trial.supervisor, trial.tracked
        if self.phase == "watching":
            reason = sup.hold_reason
            latched = sup.state is State.HOLD and tracked.camera_monitor.latched
            if latched and reason is not None and reason.cause is Cause.MONITOR:
                since = sup.transitions[-1].t
                if t - since >= OPERATOR_DELAY:
                    self.held_at = since
                    sup.hold(t)  # the operator's hold while re-registering
                    self.phase, self._seen = "registering", tracked.frames
        elif self.phase == "registering":
            if tracked.frames != self._seen and tracked.last_frame is not None:
                self._seen = tracked.frames
                self.frames.append(tracked.last_frame)
            if len(self.frames) >= REREGISTER_FRAMES:
                tracked.reregister_camera(tracked.camera_from_frames(self.frames))
                sup.release(t)  # acknowledged: resumes (or retracts) once settled
                self.phase, self.reregistered_at = "done", t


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
        feed = trial.scene.feed
        goal = feed.period + feed.latency + REACTION_MARGIN
        T_jaw_path = trial.scene.T_jaw_ct @ trial.implant.T_ct_path
        a_dt = model.a_max * world.dt
        onset = line = undo = effect = bound = None
        aborted = False
        seen = 0
        n_tr = n_pause = 0
        sideways = overshoot = peak = 0.0
        meter = ExcursionMeter()
        operator = _Operator()
        prev = np.zeros(model.nv)
        n_run = round(trial.config.max_time / world.dt)
        for k in range(n_run + round(ABORT_TIME / world.dt)):
            T_base_path = world.T_base_jaw @ T_jaw_path  # TRUE planned axis now
            lg = trial.tick()
            if onset is not None:  # the commanded acceleration after the onset
                peak = max(peak, float(np.max(np.abs(lg.dq - prev) / a_dt)))
            prev = lg.dq
            tip = (invert(T_base_path) @ np.append(trial.true_tip(), 1.0))[:3]  # TRUE path frame
            overshoot = max(overshoot, tip[2] - trial.planned_depth)
            meter.add(tip)
            if onset is None and lg.state is State.DRILL and tip[2] > ONSET_DEPTH:
                onset, n_tr, n_pause = world.t, len(sup.transitions), len(trial.loop.pause_log)
                z = model.R_tip[:, 2]
                line = (invert(T_base_path)[:3, :3] @ z, tip.copy())  # the drill axis, path frame
                undo = inject(trial, sc, T_base_path, rng)
                bound = scenario_bound(trial, sc, T_base_path, float(tip[2]))
            if undo is not None and world.t >= undo[0]:
                undo[1]()
                undo = None
            if line is not None and tip[2] > 0:
                u, o = line
                r = tip - o
                sideways = max(sideways, float(np.linalg.norm(r - (r @ u) * u)))
            if onset is not None:
                operator.tick(trial, world.t)
                tr = trial.tracked
                if effect is None and tr.frames != seen and tr.last_frame is not None:
                    seen, fr = tr.frames, tr.last_frame
                    if fr.timestamp >= onset and _lost_marker(fr):
                        effect = fr.timestamp  # the first frame the fault cost a marker
            if sup.state in (State.DONE, State.FAULT):
                break
            if k >= n_run and not aborted:  # the simulated operator ends a run still held
                sup.release(world.t)
                sup.abort(world.t, "the simulated operator: the run did not end in time")
                aborted = True
        react = None
        if onset is not None:
            times = [
                tr.t
                for tr in sup.transitions[n_tr:]
                if tr.to_state is State.HOLD
                or (tr.to_state is State.RETRACT and tr.reason.cause is not Cause.DWELL_COMPLETE)
            ]
            times += trial.loop.pause_log[n_pause:]
            t0 = effect if sc.fault in _INTERMITTENT and effect is not None else onset
            react = min(times) - t0 if times else None
        for _ in range(round(SETTLE_TIME / world.dt)):  # the arm brakes to rest
            if not np.any(lg.dq):
                break
            T_base_path = world.T_base_jaw @ T_jaw_path
            lg = trial.tick()
            peak = max(peak, float(np.max(np.abs(lg.dq - prev) / a_dt)))
            prev = lg.dq
            tip = (invert(T_base_path) @ np.append(trial.true_tip(), 1.0))[:3]
            meter.add(tip)
        still = not np.any(lg.dq)
        if sup.state is State.DONE and sup.abort_reason is None:
            outcome = "completed"
        elif tip[2] <= 0.0 and still and sup.state in (State.DONE, State.FAULT):
            outcome = "aborted_safely"
        else:
            outcome = "unsafe"  # the bur left in bone (a fault there) or the arm still moving
        exc = meter.value
        unsafe = (
            sideways > SIDEWAYS_LIMIT or exc > EXCURSION_LIMIT or overshoot > OVERSHOOT_LIMIT
            or peak > 1.0 + 1e-6
        )  # fmt: skip
        fm = trial.session.force if trial.session is not None else None
        return {
            "index": sc.index, "fault": _fault(sc), "seed": sc.seed,
            "started": onset is not None,
            "detected": react is not None,
            "reaction_ms": None if react is None else round(float(react) * 1e3, 1),
            "reaction_goal_ms": round(goal * 1e3, 2),
            "sideways_mm": round(float(sideways) * 1e3, 4), "overshoot_mm": round(float(overshoot) * 1e3, 4),
            "max_overshoot_mm": round(max(float(overshoot), 0.0) * 1e3, 4),
            "max_excursion_mm": round(exc * 1e3, 4),
            "peak_force_n": None if fm is None else round(fm.peak_axial, 2),
            "peak_accel_ratio": round(peak, 3), "final_state": sup.state.value,
            "final_depth_mm": round(float(tip[2]) * 1e3, 4),
            "reregistered": operator.reregistered_at is not None,
            "reregister_s": (
                None if operator.reregistered_at is None or operator.held_at is None
                else round(operator.reregistered_at - operator.held_at, 3)
            ),
            "operator_abort": aborted,
            "outcome": "unsafe" if unsafe else outcome,
            "causes": [tr.cause for tr in sup.transitions[n_tr:]],
            **bound_keys(bound),
        }  # fmt: skip
    finally:
        trial.close()


def beyond_reach(r: dict[str, Any]) -> bool:
    """An unsafe trial whose physics bound already breaks a limit (excursion or sideways)."""
    return r["outcome"] == "unsafe" and (
        r.get("min_excursion_bound_mm", 0.0) > EXCURSION_LIMIT * 1e3
        or r.get("min_sideways_bound_mm", 0.0) > SIDEWAYS_LIMIT * 1e3
    )


def _lost_marker(frame: Any) -> bool:
    """The frame lacks a usable pose of the tool or the patient marker."""
    return not all(usable(frame.poses.get(role)) for role in ("tool", "patient"))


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
        rt = [r["reaction_ms"] for r in rs if r["reaction_ms"] is not None]
        per[kind] = {
            "trials": len(rs),
            "detected": sum(r["detected"] for r in rs),
            "reaction_ms_max": max(rt, default=None),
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
        "unsafe_beyond_reach": int(sum(beyond_reach(r) for r in results)),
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
        "reaction_ms_goal": max((r["reaction_goal_ms"] for r in results), default=None),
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


__all__ = [
    "FAULTS",
    "Scenario",
    "beyond_reach",
    "draw_scenarios",
    "run_fault_campaign",
    "run_scenario",
    "summarize_faults",
]
