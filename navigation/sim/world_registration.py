"""The procedure's registration in a simulated world, driven lightly: for calibrating the
predicted TRE over many seeded worlds.

:class:`~navigation.sim.operator.SimulatedOperator` performs every step as a person would (it
searches the best hold for each instrument, which dominates its cost).  To check the
registration's prediction over tens of worlds only the steps the registration needs are run,
each from rendered, tracked frames of the world through the product's
:class:`~navigation.procedure.session.ProcedureSession`: the patient marker installed and
recognised, the digitizer recognised and pivot-calibrated (the operator's
:class:`~navigation.sim.motions.PivotMotion` in a divot beside the jaw, the pen's neutral hold
the working direction; wider after a refusal), and each bead digitized with the pen held as
:meth:`~navigation.sim.world.SimWorld.digitizer_pose_at` holds it (the same hold for every
bead, the tip seated at the TRUE bead centre plus a seeded error of per-axis σ
``seating`` [m]).  The handpiece is not calibrated (the registration does not need it).

:func:`registration_check` returns the session's registration result with the TRUE target
errors (``navigation.sim.procedure_truth``).  Units: m, rad.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from navigation.procedure import events as ev
from navigation.procedure.config import ProcedureConfig
from navigation.procedure.session import ProcedureSession
from navigation.sim.motions import PivotMotion, Tremor
from navigation.sim.procedure_truth import truth_report
from navigation.sim.world import DIVOT_OFFSET_CAM, SimWorld
from planning import se3
from planning.case import Case
from planning.errors import CalibrationError, DigitizationError
from planning.patient import PatientInfo

FPS = 48.0


class _Driver:
    def __init__(self, world: SimWorld, session: ProcedureSession) -> None:
        self.world, self.session = world, session
        self.tracker = world.tracker()
        self.t = 0.0

    def frame(self, poses: dict[str, Any]) -> ev.Progress:
        scene = {"patient": self.world.T_cam_patient(self.t), **poses}
        frame = self.world.render(self.t, scene)
        self.t += 1.0 / FPS
        return self.session.track(self.tracker.process(frame))


def register_in_world(
    world: SimWorld,
    case: Case,
    config: ProcedureConfig | None = None,
    *,
    seed: int = 0,
    seating: float = 0.10e-3,
    pen_tilt: float = math.radians(10.0),
) -> dict[str, Any]:
    """Run steps 1–6 and 8.. of ``case`` in ``world`` (module docstring); the registration
    step's result.  Raises :class:`CalibrationError` / :class:`DigitizationError` when the
    world's frames do not calibrate or digitize."""
    cfg = config or ProcedureConfig.quick()
    session = ProcedureSession(case, world.markers, cfg)
    d = _Driver(world, session)
    rng = np.random.default_rng([seed, 0x7E])
    session.handle(ev.InstallPatientMarker("stent clamp"))
    session.handle(ev.EnterPatient(PatientInfo("PHANTOM-TRE")))
    pen = world.digitizer_pose_at(world.implant.entry, 0.0, None)
    for role, poses in ((ev.Role.PATIENT, {}), (ev.Role.DIGITIZER, {"digitizer": pen})):
        session.handle(ev.RecogniseMarker(role))
        for _ in range(cfg.recognise_max_frames):
            if d.frame(poses).done is not None:
                break
    # the pen pivots in a divot beside the jaw, its neutral hold the working direction
    R0 = world.T_cam_jaw0[:3, :3] @ world.T_ct_tip_working()[:3, :3]
    divot = se3.apply(world.T_cam_jaw0, world.implant.entry) + DIVOT_OFFSET_CAM
    T_neutral = se3.make_transform(R0, divot) @ se3.invert(world.T_digitizer_dtip)
    b_tip = world.T_digitizer_dtip[:3, 3]
    for a, spread in enumerate((32.0, 38.0, 44.0)):  # wider after a refusal, as an operator
        motion = PivotMotion(1.25, math.radians(spread), tremor=Tremor(
            amplitude=0.03e-3, drift=0.0, seed=seed * 10 + a))  # fmt: skip
        session.handle(ev.StartPivot(ev.Role.DIGITIZER, math.radians(spread)))
        for k in range(round(1.25 * FPS)):
            d.frame({"digitizer": motion.pose(T_neutral, b_tip, k / FPS)})
        if session.handle(ev.FinishPivot()).done is not None:
            break
    else:  # pragma: no cover - the session raises on its last refusal
        raise CalibrationError(field="digitizer pivot", value="refused", expected="calibrated")
    pen_seed = int(rng.integers(2**32))
    for i, name in enumerate(case.plan.fiducial_names, 1):
        seat = world.fiducial_truth(name) + rng.normal(0.0, seating, 3)
        session.handle(ev.CapturePLM(name))
        for _ in range(cfg.digitize_max_frames):
            T = world.digitizer_pose_at(seat, d.t, np.random.default_rng(pen_seed), pen_tilt)
            if d.frame({"digitizer": T}).done is not None:
                break
        else:
            raise DigitizationError(field=f"PLM{i}", value="not digitized", expected="a window")
    p = session.handle(ev.AcceptRegistration())
    if p.redo is not None:  # the worst fiducial once more, from the same seat
        i = int(p.redo.removeprefix("digitize_plm"))
        name = case.plan.fiducial_names[i - 1]
        session.handle(ev.CapturePLM(name))
        seat = world.fiducial_truth(name) + rng.normal(0.0, seating, 3)
        for _ in range(cfg.digitize_max_frames):
            T = world.digitizer_pose_at(seat, d.t, np.random.default_rng(pen_seed), pen_tilt)
            if d.frame({"digitizer": T}).done is not None:
                break
        p = session.handle(ev.AcceptRegistration())
    return p.result


def registration_check(
    world: SimWorld, directory: str | Path, config: ProcedureConfig | None = None, seed: int = 0
) -> dict[str, Any]:
    """The registration of a fresh case in ``directory`` (:func:`register_in_world`) with the
    TRUE target errors: ``{"predicted": result, "true": truth}`` (mm)."""
    case = Case.create(Path(directory), plan=world.phantom.plan)
    result = register_in_world(world, case, config, seed=seed)
    return {"predicted": result, "true": truth_report(case, world)["registration"]}


__all__ = ["register_in_world", "registration_check"]
