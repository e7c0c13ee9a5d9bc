"""The simulated operator's hands: how each step's instruments move, frame by frame, and
which events go with them (used by :class:`navigation.sim.operator.SimulatedOperator`).

:class:`OperatorHands` owns the simulated clock, the tracker and the frame count.  Every
frame renders the patient marker on the moving jaw and the held instrument at the current
time, tracks it, advances the clock by one frame and hands the tracking result to the
procedure session — the session never sees a motion, only tracking results and events:

* recognition (steps 3–5): ``RecogniseMarker``, then the assistant's hand leaves the stent
  marker (two LEDs covered for 0.25 s) or the instrument is brought in turned away
  (:class:`~navigation.sim.motions.BringIn`), until the session has recognised it;
* tip calibration (6–7): the instrument held at the best divot (:func:`best_hold` over the
  widest pivot), ``StartPivot`` / pivot frames / ``FinishPivot`` per attempt, wider after a
  refusal; the handpiece then ``StartSpin`` / sleeve-spin frames / ``FinishSpin``;
* digitization (8..): the tip approaches the bead (``digitize_settle``), ``CapturePLM``
  (the pedal), then held on the moving bead with tremor until the session has a still
  window.  Where the tip rests is the bead centre plus a seeded error of RMS ``fle``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from navigation.procedure import events as ev
from navigation.procedure.calibration import all_refused
from navigation.procedure.session import ProcedureSession
from navigation.sim.motions import (
    BringIn,
    PivotMotion,
    SleeveSpin,
    Tremor,
    about_tip,
    best_hold,
    divot_candidates,
)
from planning import se3
from planning.case import Case
from planning.se3 import Array

MM = 1e-3
BarFactory = Callable[[str, int], Any]


class OperatorHands:
    """Moves the instruments of ``world`` for ``case``'s steps (module docstring).

    Args:
        world: a :class:`navigation.sim.world.SimWorld`.
        case: the case (its plan gives the planned entry and axis).
        config: a :class:`navigation.sim.operator.OperatorConfig`.
        t: the simulated time to start at [s].
    """

    def __init__(self, world: Any, case: Case, config: Any, t: float = 0.0) -> None:
        self.world, self.cfg, self.t = world, config, float(t)
        self.tracker = world.tracker()
        T_cam_path = world.T_cam_ct(0.0) @ case.plan.implant().T_ct_path
        self.axis_cam = T_cam_path[:3, 2]  # planned drilling direction at rest
        self.entry_cam = T_cam_path[:3, 3]
        self.frames = 0  #: frames rendered
        self.b_tip = {"tool": world.T_tool_tip[:3, 3], "digitizer": world.T_digitizer_dtip[:3, 3]}

    # --- frames -------------------------------------------------------------------------

    def frame(
        self,
        session: ProcedureSession,
        poses: dict[str, Array],
        occluded: dict[str, list[int]] | None = None,
    ) -> ev.Progress:
        """Render the patient marker (on the jaw) and ``poses`` now, advance the clock by one
        frame, track, and feed the result to ``session``."""
        scene = {"patient": self.world.T_cam_patient(self.t), **poses}
        frame = self.world.render(self.t, scene, stray=self.cfg.stray, occluded=occluded)
        self.t += 1.0 / self.cfg.fps
        self.frames += 1
        return session.track(self.tracker.process(frame))

    def place(
        self, role: str, tips_cam: Array, motion: Callable[[Array], list[Array]] | None = None
    ) -> Array:
        """How the operator holds ``role`` (:func:`best_hold`): tip at one of ``tips_cam``,
        marker facing the cameras, clear of the patient marker."""
        others = se3.apply(self.world.T_cam_patient(self.t), self.world.markers["patient"].leds)
        return best_hold(
            self.world.rig, self.world.markers[role], self.b_tip[role], tips_cam,
            self.axis_cam, others, motion,
        )  # fmt: skip

    def tremor(self, number: int, **kw: float) -> Tremor:
        base = self.cfg.tremor
        params = dict(amplitude=base.amplitude, angle=base.angle, drift=base.drift)
        return Tremor(**{**params, **kw}, seed=self.cfg.seed * 1000 + number)

    # --- steps 3–5 ----------------------------------------------------------------------

    def recognise(
        self, session: ProcedureSession, role: ev.Role, number: int, bar: BarFactory
    ) -> ev.Progress:
        """Steps 3–5 until the session has recognised the marker of ``role``."""
        progress = session.handle(ev.RecogniseMarker(role))
        max_frames = session.config.recognise_max_frames
        b = bar(f"{number} recognise {session.name(role)}", max_frames)
        if role is ev.Role.PATIENT:  # the assistant's hand leaves the stent marker
            t_clear = self.t + 0.25
        else:
            T_work = self.place(role.value, (self.entry_cam - 0.02 * self.axis_cam)[None])
            motion = BringIn(duration=0.5, tremor=self.tremor(number))
            t0 = self.t
        try:
            for _ in range(max_frames):
                if role is ev.Role.PATIENT:
                    occ = {"patient": [0, 1]} if self.t < t_clear else None
                    progress = self.frame(session, {}, occ)
                else:
                    T = motion.pose(T_work, self.b_tip[role.value], self.t - t0)
                    progress = self.frame(session, {role.value: T})
                b.update(1)
                if progress.done is not None:
                    break
        finally:
            b.close()
        return progress

    # --- steps 6–7 ----------------------------------------------------------------------

    def _motions(self, number: int) -> list[PivotMotion]:
        cfg = self.cfg
        return [
            PivotMotion(
                cfg.pivot_duration,
                spread,
                slip=cfg.pivot_slip if a == 0 else 0.0,
                tremor=self.tremor(number * 10 + a, amplitude=0.03e-3, drift=0.0),
            )
            for a, spread in enumerate(cfg.pivot_spreads)
        ]

    def _hold(self, session: ProcedureSession, n: int, pose: Callable[[float], Array],
              role: str, b: Any) -> None:  # fmt: skip
        t0 = self.t
        for _ in range(n):
            self.frame(session, {role: pose(self.t - t0)})
            b.update(1)

    def calibrate(
        self, session: ProcedureSession, role: ev.Role, number: int, bar: BarFactory
    ) -> ev.Progress:
        """Steps 6–7: pivot (wider after a refusal), and the handpiece's sleeve spin."""
        cfg, r, b_tip = self.cfg, role.value, self.b_tip[role.value]
        motions = self._motions(number)
        widest = max(motions, key=lambda m: m.spread)
        samples = np.linspace(0.0, widest.duration, 16)
        T_neutral = self.place(
            r,
            divot_candidates(self.entry_cam),
            lambda T: [widest.pose(T, b_tip, t) for t in samples],
        )
        n = max(round(cfg.pivot_duration * cfg.fps), 12)
        b = bar(f"{number} pivot {session.name(role)}", n)
        try:
            for motion in motions:
                session.handle(ev.StartPivot(role, motion.spread))
                self._hold(session, n, lambda t, m=motion: m.pose(T_neutral, b_tip, t), r, b)
                progress = session.handle(ev.FinishPivot())
                if progress.refused is None:
                    break
            else:  # out of wider motions: give up the step
                attempts = session.activity.attempts.attempts  # the TipCalibration's
                session.handle(ev.Cancel())
                raise all_refused(session.name(role), attempts)
        finally:
            b.close()
        if role is not ev.Role.TOOL:
            return progress
        axis_cam = T_neutral[:3, :3] @ self.world.T_tool_tip[:3, 2]  # the physical bit
        spin = SleeveSpin(cfg.spin_duration, cfg.spin_angle, seed=cfg.seed)
        n = max(round(cfg.spin_duration * cfg.fps), 12)
        b = bar(f"{number} sleeve spin {session.name(role)}", n)
        try:
            session.handle(ev.StartSpin())
            self._hold(session, n, lambda t: spin.pose(T_neutral, b_tip, axis_cam, t), r, b)
        finally:
            b.close()
        return session.handle(ev.FinishSpin())

    # --- steps 8.. ----------------------------------------------------------------------

    def fiducial_truth(self, index: int) -> Array:
        """Where the digitizer tip really rests on bead ``index`` (1-based), ct [m]: the TRUE
        bead centre at surgery (:meth:`SimWorld.fiducial_truth`) plus a seeded localisation
        error of RMS ``fle``."""
        name = self.world.phantom.plan.fiducial_names[index - 1]
        rng = np.random.default_rng((self.cfg.seed, 77, index))
        return self.world.fiducial_truth(name) + rng.normal(size=3) * self.cfg.fle / math.sqrt(3.0)

    def digitize(
        self, session: ProcedureSession, index: int, number: int, bar: BarFactory
    ) -> ev.Progress:
        """Steps 8..: approach bead ``index``, press the pedal, hold until digitized."""
        cfg, world = self.cfg, self.world
        p_ct = self.fiducial_truth(index)
        T_cam_ct = world.T_cam_ct(self.t)
        T_ct_hold = se3.invert(T_cam_ct) @ self.place("digitizer", se3.apply(T_cam_ct, p_ct)[None])
        b_tip = self.b_tip["digitizer"]
        tremor = self.tremor(number, amplitude=0.03e-3)
        n_settle = round(cfg.digitize_settle * cfg.fps)
        max_frames = session.config.digitize_max_frames
        b = bar(f"{number} digitize PLM{index}", n_settle + session.config.digitize_window)
        t0, progress = self.t, ev.Progress()
        try:
            for k in range(n_settle + max_frames):
                if k == n_settle:  # the pedal
                    session.handle(ev.CapturePLM(f"PLM{index}"))
                s = min((self.t - t0) / max(cfg.digitize_settle, 1e-9), 1.0)
                T = world.T_cam_ct(self.t) @ T_ct_hold  # the tip rests on the moving bead
                shift = -T[:3, :3] @ b_tip / np.linalg.norm(b_tip) * 0.015 * (1 - s) ** 2
                T = tremor.apply(about_tip(T, b_tip, np.eye(3), shift), b_tip, self.t, s >= 1.0)
                progress = self.frame(session, {"digitizer": T})
                b.update(1)
                if progress.done is not None:
                    break
        finally:
            b.close()
        return progress


__all__ = ["OperatorHands"]
