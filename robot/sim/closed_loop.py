"""One robot-held drilling with the tracker in the loop, measured from ground truth.

:class:`ClosedLoopTrial` runs the whole procedure in the PyBullet scene
(:class:`~robot.sim.scene.RobotScene`), in order, nothing taken from the truth:

1. **hand-eye calibration** — scripted arm poses seen by the camera
   (:mod:`robot.sim.calibration`) → :func:`robot.handeye.calibrate_hand_eye` (Park + refinement);
2. **tracking** starts — :class:`~robot.tracked_axis.TrackedAxis` on the hand-eye result, fed
   the calibration frames;
3. **registration** — the robot-held tip on the plan's fiducials (paper eq. 2) → SVD;
4. **checks before motion** — the plan's axis from the tracked chain must be reachable and
   dexterous from the start pose (:func:`robot.reach.check_reachable`; a
   :class:`~planning.errors.ReachabilityError` names the pose);
5. **the 1 kHz loop** (:class:`robot.loop.DrillLoop`): the camera at ``fps`` with ``latency``,
   ruckig approach re-targeted on the moving axis, align, ruckig feed to the depth stop,
   dwell, retract — the supervisor holding on stale tracking and retracting on deviations;
   after a retraction the supervisor marks retryable (a jerk of the patient, lost tracking)
   the procedure restarts (``retries``) once the simulated operator acknowledges it
   (``operator_ack``) and tracking is fresh again
   (:meth:`robot.loop.DrillLoop.acknowledge_retry`);
6. **outcome** — the TRUE tip path in the jaw's ct frame → :func:`planning.outcome.measure_hole`
   against the plan, and the **error budget** of the hole's entry / apex / axis
   (:func:`robot.sim.budget.error_budget`).

The set-up (steps 1–4) is :func:`robot.sim.trial_setup.prepare_trial`, the truth records
and the budget are :mod:`robot.sim.budget`, the settings and the result
:mod:`robot.sim.trial_config`; this module is the short loop over them.
:meth:`ClosedLoopTrial.run` does it all; :meth:`~ClosedLoopTrial.prepare` (steps 1–4) and
:meth:`~ClosedLoopTrial.tick` let a test drive the loop and inject faults (occlusions) in
between.  Units: m, rad, s.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np

from navigation.sim.error_model import ErrorModel
from planning.errors import DentnavError, ProcedureOrderError
from planning.outcome import HoleDeviation, measure_hole
from planning.plan import Implant
from planning.se3 import invert, rotation_distance
from robot.clock_sync import ClockSync
from robot.depth_margin import DepthMarginConfig, UncertainDepthMargin
from robot.handeye import HandEyeResult
from robot.lateral_admittance import AdmittanceParams
from robot.loop import DrillLoop, TickLog
from robot.model import RobotModel
from robot.served_uncertainty import (
    RegistrationInputs,
    ServedTipUncertainty,
    ServedUncertaintyConfig,
)
from robot.sim.budget import BUDGET_CHAINS, TruthRecorder, display_figures, error_budget
from robot.sim.calibration import RobotRegistration
from robot.sim.drilling_load import DrillingLoad, HoleWall
from robot.sim.excursion import excursion_in_ct
from robot.sim.scene import RobotScene, phantom_on_jaw
from robot.sim.trial_config import DEFAULT_FEED, TrialConfig, TrialResult, trial_phantom
from robot.sim.trial_setup import TrialSession, prepare_trial
from robot.supervisor import ACTIVE, State, Supervisor
from robot.tracked_axis import TrackedAxis


class ClosedLoopTrial:
    """One trial (module docstring): the scene and the arm model (owned by the loop once
    prepared), then :meth:`prepare`, :meth:`tick` / :meth:`run_loop`, :meth:`result`."""

    #: the lateral admittance every trial gets (:mod:`robot.lateral_admittance`; ``None``:
    #: none — what a test compares against)
    admittance_default: AdmittanceParams | None = AdmittanceParams()

    def __init__(self, config: TrialConfig | None = None) -> None:
        self.config = c = config or TrialConfig()
        phantom = trial_phantom(c.fiducials)
        T_jaw_ct = phantom_on_jaw(phantom)  # the phantom's own site on the jaw, whatever the plan
        if c.implant is not None:
            plan = dataclasses.replace(
                phantom.plan, implants=(c.implant, *phantom.plan.implants[1:])
            )
            phantom = dataclasses.replace(phantom, plan=plan)
        self.phantom = phantom
        self.implant: Implant = phantom.plan.implant()
        self.planned_depth = float(self.implant.drill_depth)
        self.rng = np.random.default_rng([c.seed, 0xD811])
        self.scene = RobotScene(
            c.motion, phantom, c.scene, seed=c.seed, T_jaw_ct=T_jaw_ct, errors=c.errors,
            characterise_markers=c.characterise_markers,
        )  # fmt: skip
        e = c.errors
        # the drilling forces (the flange's force/torque sensor reads them); the arm complies
        # under them with an error model, is rigid without (forces at the model's defaults)
        f = ErrorModel() if e is None else e
        self.load = DrillingLoad(
            0.0 if e is None else e.joint_compliance_rad_per_nm, f.drill_thrust_n,
            f.crest_lateral_force_n, feed_rate=c.feed.feed_rate, wall=hole_wall(f),
        )  # fmt: skip
        self.model = RobotModel()
        #: the loop's lateral admittance on the flange sensor (``None`` before
        #: :meth:`prepare`: none — the bur held where the QP puts it, the wall cut)
        self.admittance_params: AdmittanceParams | None = self.admittance_default
        self.recorder = TruthRecorder(self.scene.T_jaw_ct, self.planned_depth)
        self.session: TrialSession | None = None
        self.served: ServedTipUncertainty | None = None
        #: the depth stop's margin from the served depth's σ while aligning (None: fixed)
        self.depth_margin: UncertainDepthMargin | None = None
        self._guided_frames = 0
        #: the camera clock's offset, estimated from the approach and applied (once)
        self.clock: ClockSync | None = None
        self.retries_used = 0
        #: the bur slipped in the chuck [m]: the TRUE tip this far along the drill's axis
        #: (into bone > 0) from PyBullet's tip link, which stays where the controller thinks
        self.tip_slip = 0.0
        self._wall0 = time.perf_counter()
        self._loop_wall = 0.0

    # --- steps 1–4 -----------------------------------------------------------------------

    def prepare(self) -> TrialSession:
        """Steps 1–4; the arm is left at the start pose."""
        self.session = prepare_trial(
            self.scene, self.model, self.phantom, self.config, self.rng, self.load,
            self.admittance_params,
        )  # fmt: skip
        self.served = served_uncertainty(self.session, self.scene, self.phantom, self.model)
        self.clock = ClockSync(self.session.tracked, self.session.fused)
        c = self.config
        if self.served is not None and c.depth_confidence is not None:
            self.depth_margin = UncertainDepthMargin(
                DepthMarginConfig(base_margin=c.depth_margin, confidence=c.depth_confidence)
            )
        return self.session

    def _prepared(self) -> TrialSession:
        if self.session is None:
            raise ProcedureOrderError(
                field="ClosedLoopTrial", value="not prepared", expected="prepare() first"
            )
        return self.session

    @property
    def loop(self) -> DrillLoop | None:
        """The drilling loop (``None`` until :meth:`prepare` succeeded)."""
        return None if self.session is None else self.session.loop

    @property
    def supervisor(self) -> Supervisor:
        return self._prepared().supervisor

    @property
    def tracked(self) -> TrackedAxis:
        return self._prepared().tracked

    @property
    def t_loop0(self) -> float:
        """Time [s] the drilling loop started."""
        return self._prepared().t_loop0

    # --- step 5 ----------------------------------------------------------------------------

    def control_tick(self, p_tip: np.ndarray | None = None) -> tuple[TickLog, bool, Any]:
        """One control tick without the truth records (what the live station runs): the
        drilling load on the arm (at the TRUE tip ``p_tip``, default :meth:`true_tip`), the
        loop's tick and, on a new guidance frame, the served tip's predicted uncertainty and
        the depth stop's margin from it while aligning.  Returns the tick's log, whether it
        was a guidance frame and that frame's uncertainty (or ``None``)."""
        s, world = self._prepared(), self.scene.world
        if self.load is not None:  # the drilling load deflects the compliant joints
            p_tip = self.true_tip() if p_tip is None else p_tip
            cutting = s.supervisor.state is State.DRILL
            imp = self.implant
            self.load.apply(world, self.scene.T_base_ct(), imp.entry, imp.axis, cutting, p_tip)
        w0 = time.perf_counter()
        lg = s.loop.tick()
        self._loop_wall += time.perf_counter() - w0
        if self.clock is not None:  # the kinematic tip on the robot's clock, after the tick
            self.clock.tick(lg.t, lg.state, self.model.p_tip)
        if not (s.tracked.frames != self._guided_frames and lg.state in ACTIVE and s.loop.fresh):
            return lg, False, None
        self._guided_frames = s.tracked.frames  # a guidance frame
        fm = s.force
        load = 0.0 if fm is None else math.hypot(fm.axial, fm.lateral)
        unc = None if self.served is None else self.served.at(lg.t, self.model.p_tip, load)
        dm = self.depth_margin
        if dm is not None and lg.state is State.ALIGN:  # set before the feed starts
            dm.update(unc)
            s.loop.set_depth_margin(dm.margin)
        elif dm is not None and lg.state is State.APPROACH:  # a new hole (a retry)
            dm.reset()
        return lg, True, unc

    def tick(self) -> TickLog:
        """One control tick (:meth:`control_tick`), and the truth / budget records."""
        s, world = self._prepared(), self.scene.world
        T_base_jaw = world.T_base_jaw  # the jaw at this tick's time (before the step)
        # TRUE tip: PyBullet's link frame now (the arm as built), never the controller's model
        p_tip = self.true_tip()
        lg, guided, unc = self.control_tick(p_tip)
        self.recorder.tick(lg, T_base_jaw, p_tip, s.tracked, self.model.p_tip)
        if guided:  # served vs TRUE tip
            self.recorder.guidance(
                lg.t, s.loop.axis.T_base_path, self.model.p_tip, T_base_jaw, p_tip,
                self.implant.T_ct_path, unc,
            )  # fmt: skip
        return lg

    def true_tip(self) -> np.ndarray:
        """The TRUE tip in ``base`` [m]: PyBullet's tip link, moved by :attr:`tip_slip`
        along its axis (a bur slipped in the chuck)."""
        T = self.scene.world.link_pose("tip")
        return T[:3, 3] + self.tip_slip * T[:3, 2] if self.tip_slip else T[:3, 3]

    def run_loop(self) -> None:
        """Tick until done (restarting after a retryable abort), fault or ``max_time``."""
        s, c = self._prepared(), self.config
        for _ in range(round(c.max_time / self.scene.world.dt)):
            self.tick()
            state = s.supervisor.state
            if state is State.DONE:
                reason = s.supervisor.abort_reason
                retry = reason is not None and reason.cause.retryable and c.operator_ack
                if self.retries_used < c.retries and retry:
                    # the simulated operator acknowledges the retry; the loop refuses it
                    # while tracking is stale (the arm stays still meanwhile)
                    if s.loop.acknowledge_retry(self.scene.world.t):
                        self.retries_used += 1
                    continue
                break
            if state is State.FAULT:
                break

    # --- step 6 ----------------------------------------------------------------------------

    def result(self) -> TrialResult:
        """The outcome (the hole measured on the TRUE tip path, the budget, the figures)."""
        s, rec = self._prepared(), self.recorder
        sup = s.supervisor
        dev = _measure(rec.hole_path(), self.implant, self.phantom)
        completed = sup.state is State.DONE and sup.abort_cause is None and dev is not None
        solved = [lg.tick_time for lg in rec.logs if lg.tick_time > 0]
        sim = len(rec.logs) * self.scene.world.dt
        budget = {}
        if self.config.budget and dev is not None:
            budget = error_budget(
                rec.records, rec.tip_ct, rec.times, self.implant, dev, s.loop.qp.depth_stop.margin
            )
        return TrialResult(
            deviation=dev,
            completed=completed,
            final_state=sup.state.value,
            transitions=[(tr.t - s.t_loop0, tr.to_state.value, tr.cause) for tr in sup.transitions],
            handeye=handeye_figures(s.handeye, self.scene),
            registration=registration_figures(s.registration, self.scene, self.implant),
            budget=budget,
            sim_time=sim,
            wall_time=time.perf_counter() - self._wall0,
            loop_wall_time=self._loop_wall,
            realtime_factor=sim / self._loop_wall if self._loop_wall > 0 else math.nan,
            tick_us_median=float(np.median(solved) * 1e6) if solved else math.nan,
            frames=s.tracked.frames,
            faults=list(s.loop.faults),
            retries=self.retries_used,
            tip=tip_figures(s, self.scene),
            max_excursion_mm=excursion_in_ct(rec.tip_ct, self.implant.T_ct_path) * 1e3,
            guidance={
                **display_figures(rec.guidance_records),
                "clock_offset": clock_figures(self.clock, self.scene),
                "depth_margin_mm": s.loop.qp.depth_stop.margin * 1e3,
                "depth_sigma_mm": (
                    math.nan if self.depth_margin is None else self.depth_margin.sigma_depth * 1e3
                ),
            },
            arm=None if self.scene.arm is None else self.scene.arm.summary(),
        )

    def run(self) -> TrialResult:
        """Everything (module docstring)."""
        try:
            self.prepare()
            self.run_loop()
            return self.result()
        finally:
            self.close()

    def close(self) -> None:
        """Close the scene (the PyBullet world and the camera worker)."""
        self.scene.close()


def hole_wall(e: ErrorModel) -> HoleWall:
    """The hole's wall (:class:`~robot.sim.drilling_load.HoleWall`) from the error model's
    figures (file units: N/mm², N/mm, mm)."""
    return HoleWall(
        stiffness=e.bone_wall_stiffness_n_per_mm2 * 1e6,
        bur_stiffness=e.bur_bending_stiffness_n_per_mm * 1e3,
        side_cutting=e.side_cutting_force_n_per_mm * 1e3,
        clearance=e.hole_clearance_mm * 1e-3,
    )


def _measure(path: np.ndarray | None, implant: Implant, phantom: Any) -> HoleDeviation | None:
    """The drilled hole against the plan, or ``None`` (no hole: an aborted trial)."""
    if path is None:
        return None
    try:
        return measure_hole(path, implant, phantom.volume)
    except DentnavError:
        return None


def clock_figures(clock: ClockSync | None, scene: RobotScene) -> dict[str, Any]:
    """The camera–robot clock offset the loop estimated (:mod:`robot.clock_sync`) and the
    scene's true one (ms); empty without a fused axis or an approach."""
    fig = {} if clock is None else clock.figures()
    if not fig:
        return {}
    return {**fig, "true_ms": 0.0 if scene.errors is None else scene.errors.camera_clock_offset_ms}


def tip_compliance(model: RobotModel, joint_compliance: float) -> float:
    """The arm's tip compliance [m/N] at the model's pose from its stated joint compliance
    [rad/(N·m)]: the largest eigenvalue of ``c · Jp Jpᵀ`` (Jp the tip's translational
    Jacobian of the controller's nominal model).  The simulated arm complies with the same
    stated figure (a simplification: the system is told the maker's number, as for the LEDs'
    tolerance)."""
    J = np.asarray(model.J_lin)
    return float(joint_compliance * np.linalg.eigvalsh(J @ J.T)[-1])


def served_uncertainty(
    s: TrialSession, scene: RobotScene, phantom: Any, model: RobotModel
) -> ServedTipUncertainty | None:
    """The served tip's predictor (:mod:`robot.served_uncertainty`) from what the system
    knows: the tracker's rig and markers (the characterised geometry and its remaining LED
    error once characterised, :class:`~robot.sim.scene.RobotScene`; else the design and the
    maker's tolerance), the registration's fiducials and jitter, the tool's orientation while
    digitizing (the last registration frame the tracker processed; ``None`` without a
    calibrated tip: the kinematic tip is served)."""
    if s.fused is None:
        return None
    fr = s.tracked.last_frame
    R_reg = T_reg = None
    if fr is not None:
        tool, pat = fr.poses.get("tool"), fr.poses.get("patient")
        if tool is not None and pat is not None and tool.has_pose and pat.has_pose:
            T_reg = tool.T_cam_marker
            R_reg = pat.T_cam_marker[:3, :3].T @ T_reg[:3, :3]
    reg = s.registration
    # the plan's coordinates as the CT localised them, their FLE and the stated reseat
    _, fiducials_ct = scene.fiducial_points(phantom.plan.fiducial_names)
    st = scene.stent
    common = None if st is None else st.reseat_covariance(phantom.plan.implant().entry)
    inputs = RegistrationInputs(fiducials_ct, reg.jitter_rms, reg.frames, R_reg, T_reg, common)
    e = scene.errors
    c = 0.0 if e is None else e.joint_compliance_rad_per_nm
    # the characterisation's remaining LED error once characterised, else the maker's figure
    tol = (
        ServedUncertaintyConfig.led_tolerance
        if scene.led_tolerance is None
        else scene.led_tolerance
    )
    cfg = ServedUncertaintyConfig(
        sigma_px=max(0.1 if e is None else e.centroid_noise_px, 0.02),
        ct_fle=0.0 if st is None else st.fle_rms,
        held_compliance=tip_compliance(model, c),
        led_tolerance=tol,
    )
    return ServedTipUncertainty(s.tracked, s.fused, scene.markers, scene.tracker_rig, inputs,
                                config=cfg)  # fmt: skip


def handeye_figures(he: HandEyeResult, scene: RobotScene) -> dict[str, Any]:
    """The calibration's summary and its errors against the scene's truth (mm, deg)."""
    d = he.summary()
    d["T_base_cam_error_mm"] = float(
        np.linalg.norm(he.T_base_cam[:3, 3] - scene.T_base_cam[:3, 3]) * 1e3
    )
    d["T_base_cam_error_deg"] = math.degrees(rotation_distance(he.T_base_cam, scene.T_base_cam))
    d["T_flange_tool_error_mm"] = float(
        np.linalg.norm(he.T_flange_tool[:3, 3] - scene.T_flange_tool[:3, 3]) * 1e3
    )
    d["T_flange_tool_error_deg"] = math.degrees(
        rotation_distance(he.T_flange_tool, scene.T_flange_tool)
    )
    return d


def tip_figures(s: TrialSession, scene: RobotScene) -> dict[str, Any] | None:
    """The drill's calibration and verification, its error against PyBullet's tool → tip,
    and the optical / kinematic cross-check of the fused axis (mm, deg), or ``None``."""
    if s.tip is None:
        return None
    T_true = invert(scene.world.link_pose("tool")) @ scene.world.link_pose("tip")
    d = s.tip.summary()
    d["tip_error_mm"] = float(np.linalg.norm(s.tip.T_tool_tip[:3, 3] - T_true[:3, 3]) * 1e3)
    if s.fused is not None:
        d["cross_check"] = s.fused.summary()
    return d


def registration_figures(
    reg: RobotRegistration, scene: RobotScene, implant: Implant
) -> dict[str, Any]:
    """FRE, the TRE at the planned entry against the truth and the digitization jitter (mm)."""
    entry = (reg.T_ct_patient @ invert(scene.T_ct_patient) @ np.append(implant.entry, 1))[:3]
    return {
        "fre_mm": reg.registration.fre * 1e3,
        "tre_entry_mm": float(np.linalg.norm(entry - implant.entry) * 1e3),
        "jitter_mm": [float(j * 1e3) for j in reg.jitter_rms],
    }


def run_trial(config: TrialConfig | None = None) -> TrialResult:
    """Shorthand: ``ClosedLoopTrial(config).run()``."""
    return ClosedLoopTrial(config).run()


__all__ = [
    "BUDGET_CHAINS",
    "DEFAULT_FEED",
    "ClosedLoopTrial",
    "TrialConfig",
    "TrialResult",
    "error_budget",
    "handeye_figures",
    "hole_wall",
    "registration_figures",
    "run_trial",
    "trial_phantom",
]
