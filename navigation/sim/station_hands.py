"""The simulated operator's hands at the station: a frame feed whose instruments do what the
page's procedure asks (issue 15 §2, ``dentnav navigate --procedure`` in sim).

:class:`StationHands` is the station's source (``read()`` → a tracked
:class:`~navigation.tracking.pose_source.PoseFrame`).  Each frame it asks the station's
procedure what the operator should be doing (:meth:`StationProcedure.intent
<navigation.station.procedure.StationProcedure.intent>` — read only: the events come from
the page, the frames go to the session through the station's tracking loop) and moves the
instruments as :class:`~navigation.sim.operator_hands.OperatorHands` does for ``dentnav case
step --source sim``, with the same motions and world:

* recognition of the digitizer or handpiece (steps 4–5): brought into view turned away
  (:class:`~navigation.sim.motions.BringIn`), then held near the planned entry;
* tip calibration (6–7): held with its tip in the best divot; while a pivot is captured
  (``StartPivot`` … ``FinishPivot``) it pivots with the attempt's spread (the event's target,
  else :attr:`OperatorConfig.pivot_spreads`), while a spin is captured the handpiece turns in
  its sleeve;
* digitization (8..): the digitizer approaches the bead of the step (over
  ``digitize_settle``), then rests on the moving bead with tremor, so the pedal
  (``CapturePLM``) finds it still;
* otherwise only the patient marker is in view; once the procedure is complete, frames
  come from ``after`` (the freehand navigation feed) when given.

Only the motions are simulated; every figure is computed by the session from the tracked
frames, and the case is saved by it.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from navigation.procedure.events import Role
from navigation.procedure.session import CALIBRATE, RECOGNISE
from navigation.sim.motions import (
    BringIn,
    PivotMotion,
    SleeveSpin,
    about_tip,
    best_hold,
    divot_candidates,
)
from navigation.sim.operator import OperatorConfig
from navigation.sim.operator_hands import OperatorHands
from navigation.tracking.pose_source import PoseFrame
from planning import se3
from planning.case import Case
from planning.se3 import Array

ROLE_OF = {**{s: r for r, s in RECOGNISE.items()}, **{s: r for r, s in CALIBRATE.items()}}
CALIBRATE_STEPS = {s: r for r, s in CALIBRATE.items()}


class StationHands:
    """The station's simulated frame feed (module docstring).

    Args:
        world: a :class:`~navigation.sim.world.SimWorld` (its ``markers`` are the session's).
        case: the case the procedure runs on.
        procedure: a :class:`~navigation.station.procedure.StationProcedure` (or anything
            with ``intent()`` and ``session.last_t``).
        config: how the operator moves (:class:`OperatorConfig`).
        after: the feed read once the procedure is complete (its ``t_offset``, when it has
            one, is moved on to the hands' clock so the timestamps run on; its ``step``
            label, when it has one, says the procedure is complete).
    """

    def __init__(
        self,
        world: Any,
        case: Case,
        procedure: Any,
        config: OperatorConfig | None = None,
        *,
        after: Any | None = None,
    ) -> None:
        self.world, self.case, self.procedure = world, case, procedure
        self.cfg = config or OperatorConfig()
        self.hands = OperatorHands(world, case, self.cfg, procedure.session.last_t)
        self.after = after
        self.index = 0
        self._key: tuple[str | None, int] | None = None
        self._t_start = self.hands.t
        self._holds: dict[str, Array] = {}  # step → its held pose (cam, or ct for a bead)
        self._handed_over = False
        # the divot holds (a search of a few seconds each) are chosen while the operator
        # does the first steps, for the clock at the start: seeded runs stay reproducible
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="station-hands")
        self._divots = {
            step: self._pool.submit(self._divot_hold, step, role, self.hands.t)
            for step, role in CALIBRATE_STEPS.items()
        }

    def read(self) -> PoseFrame | None:
        intent = self.procedure.intent()
        if intent.step is None and self.after is not None:
            return self._navigation()
        self._handed_over = False
        h, step = self.hands, intent.step
        key = (step, intent.seq if step and step.startswith("calibrate_") else 0)
        if key != self._key:
            self._key, self._t_start = key, h.t
        poses = self._poses(intent, h.t - self._t_start)
        scene = {"patient": self.world.T_cam_patient(h.t), **poses}
        frame = self.world.render(h.t, scene, stray=self.cfg.stray)
        result = h.tracker.process(frame)
        label = "procedure complete" if step is None else self.case.procedure.label(step)
        pf = PoseFrame(h.t, result.markers, self.index, None, {"step": f"procedure: {label}"})
        h.t += 1.0 / self.cfg.fps
        h.frames += 1
        self.index += 1
        return pf

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
        if self.after is not None:
            self.after.close()

    # --- the motions of each step ---------------------------------------------------------

    def _navigation(self) -> PoseFrame | None:
        if not self._handed_over and hasattr(self.after, "t_offset"):
            self.after.t_offset = max(float(self.after.t_offset), self.hands.t)
        if not self._handed_over and hasattr(self.after, "step"):  # its label is stale
            self.after.step = "case: procedure complete"
        self._handed_over = True
        pf = self.after.read()
        if pf is not None:
            self.hands.t = max(self.hands.t, float(pf.timestamp))
        return pf

    def _poses(self, intent: Any, dt: float) -> dict[str, Array]:
        step = intent.step or ""
        role = ROLE_OF.get(step)
        if step.startswith("recognise_") and role is not Role.PATIENT:
            return {role.value: self._bring_in(step, role, dt)}
        if step.startswith("calibrate_"):
            return {role.value: self._calibrate(step, role, intent, dt)}
        if step.startswith("digitize_plm"):
            return {"digitizer": self._digitize(step, int(step.removeprefix("digitize_plm")), dt)}
        return {}

    def _number(self, step: str) -> int:
        return self.case.procedure.spec(step).number

    def _bring_in(self, step: str, role: Role, dt: float) -> Array:
        h = self.hands
        if step not in self._holds:
            self._holds[step] = h.place(role.value, (h.entry_cam - 0.02 * h.axis_cam)[None])
        motion = BringIn(duration=0.5, tremor=h.tremor(self._number(step)))
        return motion.pose(self._holds[step], h.b_tip[role.value], dt)

    def _pivot(self, number: int, attempt: int, spread: float | None) -> PivotMotion:
        cfg = self.cfg
        spreads = cfg.pivot_spreads
        spread = spreads[min(attempt, len(spreads) - 1)] if spread is None else spread
        tremor = self.hands.tremor(number * 10 + attempt, amplitude=0.03e-3, drift=0.0)
        return PivotMotion(cfg.pivot_duration, spread, tremor=tremor)

    def _calibrate(self, step: str, role: Role, intent: Any, dt: float) -> Array:
        h, cfg, r = self.hands, self.cfg, role.value
        b_tip, number = h.b_tip[r], self._number(step)
        T_neutral = self._divots[step].result()
        if intent.capture == "pivot":
            return self._pivot(number, intent.attempt, intent.spread).pose(T_neutral, b_tip, dt)
        if intent.capture == "spin":
            axis_cam = T_neutral[:3, :3] @ self.world.T_tool_tip[:3, 2]
            spin = SleeveSpin(cfg.spin_duration, cfg.spin_angle, seed=cfg.seed)
            return spin.pose(T_neutral, b_tip, axis_cam, dt)
        return T_neutral

    def _divot_hold(self, step: str, role: Role, t: float) -> Array:
        """How the instrument is held in the divot where its widest pivot stays in view
        (:meth:`OperatorHands.place` with the patient marker where it is at ``t``)."""
        h, r, cfg = self.hands, role.value, self.cfg
        widest = self._pivot(self._number(step), 0, max(cfg.pivot_spreads))
        samples = np.linspace(0.0, widest.duration, 16)
        others = se3.apply(self.world.T_cam_patient(t), self.world.markers["patient"].leds)
        return best_hold(
            self.world.rig, self.world.markers[r], h.b_tip[r], divot_candidates(h.entry_cam),
            h.axis_cam, others, lambda T: [widest.pose(T, h.b_tip[r], s) for s in samples],
        )  # fmt: skip

    def _digitize(self, step: str, index: int, dt: float) -> Array:
        h, world, cfg = self.hands, self.world, self.cfg
        b_tip = h.b_tip["digitizer"]
        if step not in self._holds:  # where the tip rests on the bead, ct frame
            T_cam_ct = world.T_cam_ct(h.t)
            p_cam = T_cam_ct[:3, :3] @ h.fiducial_truth(index) + T_cam_ct[:3, 3]
            self._holds[step] = np.linalg.inv(T_cam_ct) @ h.place("digitizer", p_cam[None])
        s = min(dt / max(cfg.digitize_settle, 1e-9), 1.0)
        T = world.T_cam_ct(h.t) @ self._holds[step]  # the tip rests on the moving bead
        shift = -T[:3, :3] @ b_tip / np.linalg.norm(b_tip) * 0.015 * (1 - s) ** 2
        tremor = h.tremor(self._number(step), amplitude=0.03e-3)
        return tremor.apply(about_tip(T, b_tip, np.eye(3), shift), b_tip, h.t, s >= 1.0)


__all__ = ["StationHands"]
