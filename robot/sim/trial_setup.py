"""Set-up of one closed-loop trial, steps 1–4 of :mod:`robot.sim.closed_loop`, as functions.

Each step takes what it needs and returns what it made — nothing is read back from an object
half built:

1. :func:`calibrate` — scripted arm poses seen by the camera → hand-eye (Park + refinement);
2. :func:`start_tracking` — :class:`~robot.tracked_axis.TrackedAxis` on that result (and the
   error-budget chains with parts of the truth), fed the calibration frames; with an error
   model (``config.errors``) the drill tip is then calibrated and verified on a divot
   (:func:`robot.sim.tip_calibration.calibrate_tip`: a refusal raises before any motion);
3. :func:`register` — the robot-held tip on the plan's fiducials (paper eq. 2) → SVD; with a
   calibrated tip the drill digitizes optically (its tracked pose and the calibrated tip);
4. :func:`start_pose`, the reachability check and :func:`build_loop` — the seeded start pose,
   :func:`robot.reach.check_reachable` from it, then the QP, the supervisor and the 1 kHz
   :class:`~robot.loop.DrillLoop` — whose axis source, with a calibrated tip, is the
   :class:`~robot.tip_fusion.FusedAxis` (the optical tip served); :func:`schedule_faults` puts the trial's jerk and
   occlusions on the loop's clock.  The supervisor's stale time is derived for the scene's
   camera (:func:`tracker_limits`: its frame rate, latency and jitter — 48 FPS under the error
   model), the depth stop leads by the patient's axial velocity over :func:`depth_lead_time`,
   and with a drilling load the flange's force/torque sensor (:mod:`robot.sim.ft_sensor`)
   feeds the loop's :class:`~robot.force_monitor.ForceMonitor` and its lateral admittance
   (:class:`~robot.lateral_admittance.LateralAdmittance`: in bone the bur yields sideways to
   the hole wall's force).

:func:`prepare_trial` runs them in order and returns a :class:`TrialSession`.  Units: m, rad, s.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from navigation.calibration.registration import Registration
from navigation.sim.jaw_motion import CompositeMotion
from navigation.tracking.pose_refine import RayNoise
from planning.phantom import Phantom
from planning.plan import Implant
from planning.se3 import Array, from_rotvec, invert
from robot.controller import make_drill_qp
from robot.feed import RuckigFeed, TaskSpaceApproach
from robot.force_monitor import ForceLimits, ForceMonitor
from robot.handeye import HandEyeResult, calibrate_hand_eye
from robot.lateral_admittance import AdmittanceParams, LateralAdmittance
from robot.loop import DrillLoop
from robot.model import RobotModel
from robot.reach import check_reachable, solve_ik
from robot.sim.budget import BUDGET_CHAINS
from robot.sim.calibration import (
    RobotRegistration,
    collect_hand_eye,
    handeye_configurations,
    register_with_robot,
)
from robot.sim.drilling_load import DrillingLoad
from robot.sim.ft_sensor import ForceSensorSpec, SimForceSensor
from robot.sim.scene import RobotScene
from robot.sim.tip_calibration import TipCalibration, calibrate_tip
from robot.sim.trial_config import TrialConfig
from robot.sim.world import PyBulletBackend
from robot.supervisor import Supervisor, SupervisorConfig, SupervisorLimits
from robot.tip_fusion import FusedAxis
from robot.tracked_axis import ChainCalibration, TrackedAxis, TrackedFrame, TrackingConfig


class HandEye(NamedTuple):
    """Step 1: the calibration and the camera frames it was computed from."""

    result: HandEyeResult
    frames: list[TrackedFrame]


class TrialSession(NamedTuple):
    """A prepared trial: the calibrations, the tracker, the supervisor and the loop, and the
    time [s] the loop starts; with an error model the drill's calibration and the fused axis
    the loop is given (its kinematic cross-check)."""

    handeye: HandEyeResult
    registration: RobotRegistration
    tracked: TrackedAxis
    supervisor: Supervisor
    loop: DrillLoop
    t_loop0: float
    tip: TipCalibration | None = None
    fused: FusedAxis | None = None
    force: ForceMonitor | None = None
    sensor: SimForceSensor | None = None
    admittance: LateralAdmittance | None = None


def calibrate(scene: RobotScene, model: RobotModel, config: TrialConfig) -> HandEye:
    """Step 1: hand-eye calibration from ``config.handeye_poses`` scripted poses."""
    q_ready = scene.world.layout.q_ready
    configs = handeye_configurations(model, q_ready, config.handeye_poses)
    data = collect_hand_eye(scene, model, configs, config.handeye_frames)
    result = calibrate_hand_eye(
        data.T_base_flange, data.T_cam_tool, marker_points=scene.markers["tool"].leds
    )
    return HandEye(result, data.frames)


def chain(
    handeye: HandEyeResult,
    scene: RobotScene,
    implant: Implant,
    truth: tuple[str, ...],
    T_ct_patient: Array,
) -> ChainCalibration:
    """The chain's calibrated values, with the parts named in ``truth`` (``"handeye"``,
    ``"registration"``) replaced by the simulation's."""
    X, Z = handeye.T_flange_tool, handeye.T_base_cam
    if "handeye" in truth:
        X, Z = scene.T_flange_tool, scene.T_base_cam
    reg = scene.T_ct_patient if "registration" in truth else T_ct_patient
    return ChainCalibration(X, Z, reg, implant.T_ct_path)


def start_tracking(
    scene: RobotScene, model: RobotModel, implant: Implant, he: HandEye, config: TrialConfig
) -> TrackedAxis:
    """Step 2: the tracker on the hand-eye result (registration provisional), fed the
    calibration frames; with ``config.budget`` also the :data:`BUDGET_CHAINS`."""
    provisional = np.eye(4)  # replaced by the registration (step 3)
    e = config.errors
    noise_px = config.scene.centroid_noise_px if e is None else e.centroid_noise_px
    diag = {}
    if config.budget:
        diag = {
            k: chain(he.result, scene, implant, v, provisional) for k, v in BUDGET_CHAINS.items()
        }
    tracked = TrackedAxis(
        scene.feed,
        model,
        chain(he.result, scene, implant, (), provisional),
        config.tracking,
        patient_point=scene.patient_centroid,
        diagnostics=diag,
        seed=config.seed,
        noise=RayNoise(
            scene.tracker_rig,  # the rig the tracker was given (not the renderer's)
            max(noise_px, 0.02),
            len(scene.markers["patient"].leds),
        ),
    )
    for fr in he.frames:
        tracked.process(fr)
    return tracked


def register(
    scene: RobotScene,
    model: RobotModel,
    tracked: TrackedAxis,
    phantom: Phantom,
    implant: Implant,
    config: TrialConfig,
    rng: np.random.Generator,
    tip: TipCalibration | None = None,
) -> RobotRegistration:
    """Step 3: digitize the fiducials with the robot-held tip (optically with a calibrated
    ``tip``, seated with the error model's ``digitization_error_mm``) — the tip seats on the
    TRUE beads at surgery, the fit takes the plan's coordinates as the CT localised them
    (:meth:`RobotScene.fiducial_points`); the tracker (and the budget chains that do not take
    the true registration) get the result."""
    scene.world.reset_joints(scene.world.layout.q_ready)
    plan = phantom.plan
    seat = {} if config.errors is None else {
        "seating_error": config.errors.digitization_error_mm * 1e-3
    }  # fmt: skip
    seat_ct, plan_ct = scene.fiducial_points(plan.fiducial_names)
    registration = register_with_robot(
        scene, model, tracked, seat_ct, plan.fiducial_names,
        frames=config.registration_frames, rng=rng,
        T_tool_tip=None if tip is None else tip.T_tool_tip, **seat,
    )  # fmt: skip
    if scene.stent is not None:  # registered to the CT's beads, not to where the tip sat
        fit = Registration.fit(plan_ct, registration.points_patient, plan.fiducial_names)
        registration = registration._replace(registration=fit)
    T = registration.T_ct_patient
    tracked.set_registration(T)
    for name, truth in BUDGET_CHAINS.items():
        if name in tracked.diagnostics and "registration" not in truth:
            tracked.diagnostics[name].T_patient_path = invert(T) @ implant.T_ct_path
    return registration


def start_pose(
    scene: RobotScene,
    model: RobotModel,
    tracked: TrackedAxis,
    config: TrialConfig,
    rng: np.random.Generator,
) -> Array:
    """A seeded start configuration [rad]: the tip ``start_distance`` from the pre-entry point
    (in a random upward-leaning direction) and the drill ``start_angle`` off the axis."""
    T_path = tracked.axis(scene.world.t)
    d = rng.normal(size=3)
    d[2] = abs(d[2]) + 0.5
    d /= np.linalg.norm(d)
    ax = rng.normal(size=3)
    ax -= (ax @ T_path[:3, 2]) * T_path[:3, 2]
    ax /= np.linalg.norm(ax)
    T = T_path.copy()
    T[:3, 3] = T_path[:3, 3] - config.standoff * T_path[:3, 2] + config.start_distance * d
    T[:3, :3] = from_rotvec(ax * config.start_angle)[:3, :3] @ T_path[:3, :3]
    return solve_ik(model, "tip", T, scene.world.layout.q_ready, axis_only=True).q


#: The loop's lateral admittance by default (:mod:`robot.lateral_admittance`).
DEFAULT_ADMITTANCE = AdmittanceParams()
#: The stale time's margin over the worst pose age with one missed frame [s].
STALE_MARGIN = 5e-3
#: What the depth lead adds to the tracked pose's age: the control tick and the arm's braking
#: from the feed within its acceleration limits [s].
REACTION_MARGIN = 10e-3


def tracker_limits(
    scene: RobotScene, limits: SupervisorLimits, jitter: float | None = None
) -> SupervisorLimits:
    """``limits`` with the stale time derived for the scene's camera
    (:meth:`SupervisorLimits.for_tracker`: latency + the tracker's stated ``jitter`` [s]
    (default :attr:`robot.tracked_axis.TrackingConfig.stated_jitter`; never the feed's true
    jitter), the frame period, one missed frame
    tolerated, :data:`STALE_MARGIN`) — unless ``limits`` set a stale time of their own (one
    other than the design's 60 Hz default).  At 48 FPS, 20 ms ± 5 ms: 20 + 5 + 2 × 20.8 + 5 =
    71.7 ms (a pose reaches 66.7 ms with one frame lost, +1 ms of tick: 4 ms to spare); the
    60 Hz default of 58.3 ms would hold at every missed frame."""
    if limits.stale_time != SupervisorLimits().stale_time:
        return limits
    f = scene.feed
    j = TrackingConfig().stated_jitter if jitter is None else jitter
    kw = {k: v for k, v in dataclasses.asdict(limits).items() if k != "stale_time"}
    return SupervisorLimits.for_tracker(
        f.latency + j, f.period, missed_frames=1, margin=STALE_MARGIN, **kw
    )


def depth_lead_time(scene: RobotScene, jitter: float | None = None) -> float:
    """The reaction time [s] the depth stop leads by (× the patient's axial velocity): the
    tracked pose's worst age between frames (latency + the stated ``jitter``, as for
    :func:`tracker_limits`, + one period) and :data:`REACTION_MARGIN` — 20 + 5 + 20.8 + 10 =
    55.8 ms at 48 FPS."""
    f = scene.feed
    j = TrackingConfig().stated_jitter if jitter is None else jitter
    return f.latency + j + f.period + REACTION_MARGIN


def force_sensing(
    scene: RobotScene, load: DrillingLoad, seed: int, spec: ForceSensorSpec | None = None,
    limits: ForceLimits | None = None,
) -> tuple[SimForceSensor, ForceMonitor]:  # fmt: skip
    """The flange's simulated sensor on ``load`` (the TRUE force, PyBullet's flange and tip)
    and the product's monitor of it."""
    w = scene.world

    def probe() -> tuple[Array, Array, Array, bool]:
        return load.force, w.link_pose("flange"), w.link_pose("tip")[:3, 3], load.depth > 0.0

    sensor = SimForceSensor(spec, seed=seed, probe=probe)
    return sensor, ForceMonitor(sensor, limits)


def build_loop(
    scene: RobotScene,
    model: RobotModel,
    tracked: TrackedAxis,
    planned_depth: float,
    config: TrialConfig,
    axis_source: FusedAxis | None = None,
    force: ForceMonitor | None = None,
    admittance: LateralAdmittance | None = None,
) -> tuple[DrillLoop, Supervisor]:
    """Step 4's end: the drill QP, the supervisor (its stale time for the scene's camera:
    :func:`tracker_limits`) and the loop on the PyBullet backend (its axis source
    ``axis_source``, default ``tracked``; ``force``: the force monitor; ``admittance``: the
    lateral admittance on its readings)."""
    q_ready = scene.world.layout.q_ready
    qp = make_drill_qp(model, planned_depth, q_ready, depth_margin=config.depth_margin)
    supervisor = Supervisor(
        SupervisorConfig.for_plan(
            planned_depth, config.depth_margin, config.standoff,
            tracker_limits(scene, config.supervisor, config.tracking.stated_jitter),
        )
    )  # fmt: skip
    loop = DrillLoop(
        PyBulletBackend(scene.world),
        model,
        qp,
        supervisor,
        tracked if axis_source is None else axis_source,
        RuckigFeed(config.feed),
        retract=RuckigFeed(config.feed, "retract"),
        approach=TaskSpaceApproach(config.standoff, scene.world.dt),
        force_monitor=force,
        depth_lead_time=depth_lead_time(scene, config.tracking.stated_jitter),
        admittance=admittance,
    )
    return loop, supervisor


def schedule_faults(scene: RobotScene, config: TrialConfig, t_loop0: float) -> None:
    """The trial's jerk (superposed on any jaw motion) and occlusions, on the loop's clock."""
    if config.jerk is not None:
        jerk = dataclasses.replace(config.jerk, t0=t_loop0 + config.jerk.t0)
        jm = scene.world.jaw_motion
        jm.motion = CompositeMotion(jm.motion, jerk)
    scene.feed.occlusions.extend(
        o._replace(start=o.start + t_loop0, end=o.end + t_loop0) for o in config.occlusions
    )


def prepare_trial(
    scene: RobotScene,
    model: RobotModel,
    phantom: Phantom,
    config: TrialConfig,
    rng: np.random.Generator,
    load: DrillingLoad | None = None,
    admittance: AdmittanceParams | None = DEFAULT_ADMITTANCE,
) -> TrialSession:
    """Steps 1–4 (module docstring); the arm is left at the start pose, the supervisor
    started.  ``load``: the drilling load the flange's force/torque sensor reads (``None``: no
    sensor); ``admittance``: the parameters of the loop's lateral admittance on that sensor
    (:mod:`robot.lateral_admittance`; ``None``: none, the bur held where the QP puts it).  A plan out of reach raises :class:`~planning.errors.ReachabilityError` before
    any motion."""
    implant = phantom.plan.implant()
    planned_depth = float(implant.drill_depth)
    he = calibrate(scene, model, config)
    tracked = start_tracking(scene, model, implant, he, config)
    tip = fused = None
    if config.errors is not None:
        scene.world.reset_joints(scene.world.layout.q_ready)
        scene.world.step(20)
        tip = calibrate_tip(
            scene, model, he.result.T_flange_tool, implant.entry, rng,
            divot_error=config.errors.divot_position_error_mm * 1e-3,
        )  # fmt: skip
        fused = FusedAxis(tracked, model, tip.T_tool_tip, config.fusion)
    registration = register(scene, model, tracked, phantom, implant, config, rng, tip)
    q0 = start_pose(scene, model, tracked, config, rng)
    scene.world.reset_joints(q0)
    scene.world.step(20)
    check_reachable(
        model, tracked.axis(scene.world.t), planned_depth, q0, standoff=config.standoff,
        q_ref=scene.world.layout.q_ready, max_ticks=2500,
        tol_lateral=5e-5, tol_angle=math.radians(0.05), tol_depth=5e-5,
    )  # fmt: skip
    sensor = force = yielding = None
    if load is not None:
        sensor, force = force_sensing(scene, load, config.seed)
        if admittance is not None:  # the bur yields to the wall's force in bone
            yielding = LateralAdmittance(admittance)
    loop, supervisor = build_loop(
        scene, model, tracked, planned_depth, config, fused, force, yielding
    )
    scene.feed.reset_clock()
    t_loop0 = scene.world.t
    schedule_faults(scene, config, t_loop0)
    supervisor.start(t_loop0)
    return TrialSession(
        he.result,
        registration,
        tracked,
        supervisor,
        loop,
        t_loop0,
        tip,
        fused,
        force,
        sensor,
        yielding,
    )


__all__ = [
    "HandEye",
    "TrialSession",
    "build_loop",
    "calibrate",
    "chain",
    "depth_lead_time",
    "force_sensing",
    "prepare_trial",
    "register",
    "schedule_faults",
    "start_pose",
    "start_tracking",
    "tracker_limits",
]
