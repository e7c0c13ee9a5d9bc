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
   after a retraction for a deviation (a jerk of the patient) the procedure restarts
   (``retries``);
6. **outcome** — the TRUE tip path in the jaw's ct frame → :func:`planning.outcome.measure_hole`
   against the plan, and the **error budget** of the hole's entry / apex / axis
   (:func:`error_budget`).

:meth:`ClosedLoopTrial.run` does it all; :meth:`prepare` (steps 1–4) and :meth:`tick` let a
test drive the loop and inject faults (occlusions) in between.  Units: m, rad, s.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from navigation.sim.freehand import Occlusion
from navigation.sim.jaw_motion import CompositeMotion, Jerk
from navigation.sim.patient_motion import PatientMotion
from navigation.tracking.pose_refine import RayNoise
from planning.errors import DentnavError, InputError
from planning.outcome import HoleDeviation, measure_hole
from planning.phantom import Phantom, PhantomSpec, make_phantom
from planning.plan import Implant
from planning.se3 import Array, angle_between, invert
from planning.trajectory import FeedLimits
from robot.controller import make_drill_qp
from robot.feed import RuckigFeed, TaskSpaceApproach
from robot.handeye import HandEyeResult, calibrate_hand_eye
from robot.loop import DrillLoop, TickLog
from robot.model import RobotModel
from robot.reach import check_reachable
from robot.sim.calibration import (
    RobotRegistration,
    collect_hand_eye,
    handeye_configurations,
    register_with_robot,
)
from robot.sim.scene import RobotScene, SceneConfig, phantom_on_jaw
from robot.sim.world import PyBulletBackend
from robot.supervisor import State, Supervisor, SupervisorConfig, SupervisorLimits
from robot.tracked_axis import ChainCalibration, TrackedAxis, TrackingConfig

#: The error-budget chains: name → which calibrated values are replaced by the truth.
BUDGET_CHAINS = {
    "true_registration": ("registration",),
    "true_handeye": ("handeye",),
    "tracking_only": ("registration", "handeye"),
}

#: Default drilling feed: 2 mm/s into bone, jerk-limited; retract at 10 mm/s.
DEFAULT_FEED = FeedLimits(
    feed_rate=2e-3,
    feed_acceleration=20e-3,
    feed_jerk=200e-3,
    retract_rate=10e-3,
    retract_acceleration=100e-3,
    retract_jerk=1000e-3,
)


@dataclass(frozen=True)
class TrialConfig:
    """Settings of one trial (SI units).

    seed: seeds the camera noise, the seating errors and the start pose.
    implant: the planned implant (default: the phantom plan's); motion: the patient's motion
    (default still).  scene / tracking: camera and estimator settings.  feed: drilling
    limits.  standoff: pre-entry distance above the entry [m]; depth_margin: the depth stop's
    margin below the plan [m].  start_angle [rad] / start_distance [m]: how far the start
    pose is from the pre-entry pose (random direction).  handeye_poses / handeye_frames /
    registration_frames: calibration effort.  jerk: a sudden patient move superposed on the
    motion (its ``t0`` from the start of the drilling loop).  occlusions: LED occlusions
    (times from the start of the drilling loop).  max_time: the loop's time limit [s].
    retries: restarts after a retraction the supervisor marks retryable (a deviation, lost
    tracking).  budget: run the error-budget chains.  supervisor: the supervisor's times and
    tolerances (:class:`~robot.supervisor.SupervisorLimits`, e.g. ``dwell_time``).
    """

    seed: int = 0
    implant: Implant | None = None
    motion: PatientMotion | None = None
    scene: SceneConfig = field(default_factory=SceneConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    feed: FeedLimits = DEFAULT_FEED
    standoff: float = 5e-3
    depth_margin: float = 1e-4
    start_angle: float = math.radians(8.0)
    start_distance: float = 0.03
    handeye_poses: int = 12
    handeye_frames: int = 8
    registration_frames: int = 60
    fiducials: int = 6
    jerk: Jerk | None = None
    occlusions: tuple[Occlusion, ...] = ()
    max_time: float = 30.0
    retries: int = 1
    budget: bool = True
    supervisor: SupervisorLimits = field(default_factory=SupervisorLimits)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.depth_margin) and 0.0 <= self.depth_margin <= 2e-3):
            raise InputError(field="depth_margin", value=self.depth_margin, expected="0–2 mm [m]")
        if not (math.isfinite(self.max_time) and self.max_time > 0):
            raise InputError(field="max_time", value=self.max_time, expected="> 0 s")


class TrialResult(NamedTuple):
    """Outcome of one trial.

    deviation: the hole against the plan (None if no hole was drilled); completed: the
    procedure ended in ``done`` at the planned depth; final_state; transitions (t, to, cause);
    handeye / registration: calibration figures; budget: the error budget (mm, deg);
    sim_time [s] of the loop, wall_time [s] of the whole trial, loop_wall_time [s] of the loop;
    realtime_factor of the loop; tick_us_median: the controller's median tick; frames:
    camera frames tracked; faults: loop exceptions caught; retries used.
    """

    deviation: HoleDeviation | None
    completed: bool
    final_state: str
    transitions: list[tuple[float, str, str]]
    handeye: dict[str, Any]
    registration: dict[str, Any]
    budget: dict[str, float]
    sim_time: float
    wall_time: float
    loop_wall_time: float
    realtime_factor: float
    tick_us_median: float
    frames: int
    faults: list[str]
    retries: int

    def to_dict(self) -> dict[str, Any]:
        d = self._asdict()
        d["deviation"] = None if self.deviation is None else self.deviation.to_dict()
        d["transitions"] = [
            {"t": round(t, 4), "to": to, "cause": cause} for t, to, cause in self.transitions
        ]
        return d


class _Record(NamedTuple):
    t: float
    entry: Array  # estimated planned entry [m, ct], per chain
    apex: Array  # estimated planned drill end [m, ct]


@functools.lru_cache(maxsize=4)
def _phantom(n_fiducials: int) -> Phantom:
    """The synthetic phantom with ``n_fiducials`` beads (built once per process: ~1 s)."""
    if not (isinstance(n_fiducials, int) and 3 <= n_fiducials <= 6):
        raise InputError(field="fiducials", value=n_fiducials, expected="an integer 3–6")
    return make_phantom(PhantomSpec(n_fiducials=n_fiducials))


class ClosedLoopTrial:
    """One trial (module docstring)."""

    def __init__(self, config: TrialConfig | None = None) -> None:
        self.config = config or TrialConfig()
        c = self.config
        phantom = _phantom(c.fiducials)
        T_jaw_ct = phantom_on_jaw(phantom)  # the phantom's own site on the jaw, whatever the plan
        if c.implant is not None:
            plan = dataclasses.replace(
                phantom.plan, implants=(c.implant, *phantom.plan.implants[1:])
            )
            phantom = dataclasses.replace(phantom, plan=plan)
        self.implant: Implant = phantom.plan.implant()
        self.phantom = phantom
        self.rng = np.random.default_rng([c.seed, 0xD811])
        self.scene = RobotScene(c.motion, phantom, c.scene, seed=c.seed, T_jaw_ct=T_jaw_ct)
        self.model = RobotModel()
        self.planned_depth = float(self.implant.drill_depth)
        self.handeye: HandEyeResult | None = None
        self.registration: RobotRegistration | None = None
        self.tracked: TrackedAxis | None = None
        self.loop: DrillLoop | None = None
        self.supervisor: Supervisor | None = None
        self.logs: list[TickLog] = []
        self._truth: list[tuple[Array, Array]] = []  # (T_base_jaw, p_base_tip) per tick
        self._tip_ct: Array | None = None
        self.records: dict[str, list[_Record]] = {}
        self.retries_used = 0
        self.t_loop0 = 0.0
        self._wall0 = time.perf_counter()
        self._loop_wall = 0.0
        self._frames_seen = 0

    # --- steps 1–4 -----------------------------------------------------------------------

    def calibrate_hand_eye(self) -> HandEyeResult:
        c, sc = self.config, self.scene
        q_ready = sc.world.layout.q_ready
        configs = handeye_configurations(self.model, q_ready, c.handeye_poses)
        data = collect_hand_eye(sc, self.model, configs, c.handeye_frames)
        self.handeye = calibrate_hand_eye(
            data.T_base_flange, data.T_cam_tool, marker_points=sc.markers["tool"].leds
        )
        self._he_frames = data.frames
        return self.handeye

    def _chain(self, truth: tuple[str, ...], T_ct_patient: Array) -> ChainCalibration:
        he, sc = self.handeye, self.scene
        assert he is not None
        X, Z = he.T_flange_tool, he.T_base_cam
        if "handeye" in truth:
            X, Z = sc.T_flange_tool, sc.T_base_cam
        reg = sc.T_ct_patient if "registration" in truth else T_ct_patient
        return ChainCalibration(X, Z, reg, self.implant.T_ct_path)

    def start_tracking(self) -> TrackedAxis:
        c, sc = self.config, self.scene
        provisional = np.eye(4)  # replaced by the registration (step 3)
        diag = {}
        if c.budget:
            diag = {k: self._chain(v, provisional) for k, v in BUDGET_CHAINS.items()}
        self.tracked = TrackedAxis(
            sc.feed,
            self.model,
            self._chain((), provisional),
            c.tracking,
            patient_point=sc.patient_centroid,
            diagnostics=diag,
            seed=c.seed,
            noise=RayNoise(
                sc.rig, max(c.scene.centroid_noise_px, 0.02), len(sc.markers["patient"].leds)
            ),
        )
        for fr in self._he_frames:
            self.tracked.process(fr)
        return self.tracked

    def register(self) -> RobotRegistration:
        c, sc, tr = self.config, self.scene, self.tracked
        assert tr is not None
        sc.world.reset_joints(sc.world.layout.q_ready)
        plan = self.phantom.plan
        self.registration = register_with_robot(
            sc, self.model, tr, plan.fiducial_points(), plan.fiducial_names,
            frames=c.registration_frames, rng=self.rng,
        )  # fmt: skip
        T = self.registration.T_ct_patient
        tr.set_registration(T)
        for name, truth in BUDGET_CHAINS.items():
            if name in tr.diagnostics and "registration" not in truth:
                tr.diagnostics[name].T_patient_path = invert(T) @ self.implant.T_ct_path
        return self.registration

    def start_pose(self) -> Array:
        """A seeded start configuration: the tip ``start_distance`` from the pre-entry point
        (in a random upward-leaning direction) and the drill ``start_angle`` off the axis."""
        from planning.se3 import from_rotvec
        from robot.reach import solve_ik

        c, sc, tr = self.config, self.scene, self.tracked
        assert tr is not None
        T_path = tr.axis(sc.world.t)
        d = self.rng.normal(size=3)
        d[2] = abs(d[2]) + 0.5
        d /= np.linalg.norm(d)
        ax = self.rng.normal(size=3)
        ax -= (ax @ T_path[:3, 2]) * T_path[:3, 2]
        ax /= np.linalg.norm(ax)
        T = T_path.copy()
        T[:3, 3] = T_path[:3, 3] - c.standoff * T_path[:3, 2] + c.start_distance * d
        T[:3, :3] = from_rotvec(ax * c.start_angle)[:3, :3] @ T_path[:3, :3]
        return solve_ik(self.model, "tip", T, sc.world.layout.q_ready, axis_only=True).q

    def prepare(self) -> None:
        """Steps 1–4 of the module docstring; the arm is left at the start pose."""
        c, sc = self.config, self.scene
        self.calibrate_hand_eye()
        self.start_tracking()
        self.register()
        q0 = self.start_pose()
        sc.world.reset_joints(q0)
        sc.world.step(20)
        tr = self.tracked
        assert tr is not None
        T_path = tr.axis(sc.world.t)
        check_reachable(
            self.model, T_path, self.planned_depth, q0, standoff=c.standoff,
            q_ref=sc.world.layout.q_ready, max_ticks=2500,
            tol_lateral=5e-5, tol_angle=math.radians(0.05), tol_depth=5e-5,
        )  # fmt: skip
        qp = make_drill_qp(
            self.model, self.planned_depth, sc.world.layout.q_ready, depth_margin=c.depth_margin
        )
        sup_cfg = SupervisorConfig.for_plan(
            self.planned_depth, c.depth_margin, c.standoff, c.supervisor
        )
        self.supervisor = Supervisor(sup_cfg)
        self.loop = DrillLoop(
            PyBulletBackend(sc.world),
            self.model,
            qp,
            self.supervisor,
            tr,
            RuckigFeed(c.feed),
            retract=RuckigFeed(c.feed, "retract"),
            approach=TaskSpaceApproach(c.standoff, sc.world.dt),
        )
        sc.feed.reset_clock()
        self.t_loop0 = sc.world.t
        if c.jerk is not None:
            jerk = dataclasses.replace(c.jerk, t0=self.t_loop0 + c.jerk.t0)
            jm = sc.world.jaw_motion  # any JawMotion: the jerk is superposed on it
            jm.motion = CompositeMotion(jm.motion, jerk)
        sc.feed.occlusions.extend(
            o._replace(start=o.start + self.t_loop0, end=o.end + self.t_loop0) for o in c.occlusions
        )
        self.supervisor.start(self.t_loop0)

    # --- step 5 ----------------------------------------------------------------------------

    def tick(self) -> TickLog:
        """One control tick, and the truth / budget records."""
        loop, sc, tr = self.loop, self.scene, self.tracked
        assert loop is not None and tr is not None
        T_base_jaw = sc.world.T_base_jaw  # the jaw at this tick's time (before the step)
        w0 = time.perf_counter()
        lg = loop.tick()
        self._loop_wall += time.perf_counter() - w0
        self.logs.append(lg)
        # TRUE tip in ct (see :attr:`tip_ct`): the model's tip at the measured joints (same
        # URDF as PyBullet) against the jaw's pose at the tick's time
        self._truth.append((T_base_jaw, np.array(self.model.p_tip)))
        self._tip_ct = None
        if tr.frames != self._frames_seen and lg.state in (State.DRILL, State.DWELL, State.ALIGN):
            self._frames_seen = tr.frames
            self._record(lg.t, invert(T_base_jaw @ sc.T_jaw_ct))
        return lg

    @property
    def tip_ct(self) -> Array:
        """The TRUE tip path [m] in ct, one row per tick (N, 3)."""
        if self._tip_ct is None:
            if not self._truth:
                return np.zeros((0, 3))
            J = np.array([T for T, _ in self._truth]) @ self.scene.T_jaw_ct  # T_base_ct
            p = np.array([q for _, q in self._truth])
            d = p - J[:, :3, 3]
            self._tip_ct = np.einsum("nji,nj->ni", J[:, :3, :3], d)  # Rᵀ (p − o)
        return self._tip_ct

    def _record(self, t: float, T_ct_base: Array) -> None:
        tr = self.tracked
        assert tr is not None
        D = self.planned_depth
        for name in (None, *tr.diagnostics):
            T = tr.axis(t, name)
            if T is None:
                continue
            T = T_ct_base @ T
            e, z = T[:3, 3], T[:3, 2]
            self.records.setdefault(name or "used", []).append(_Record(t, e, e + D * z))

    def run_loop(self) -> None:
        loop, sup = self.loop, self.supervisor
        assert loop is not None and sup is not None
        c = self.config
        n = round(c.max_time / self.scene.world.dt)
        for _ in range(n):
            self.tick()
            if sup.state is State.DONE:
                reason = sup.abort_reason
                if self.retries_used < c.retries and reason is not None and reason.cause.retryable:
                    self.retries_used += 1
                    loop.restart(self.scene.world.t)
                    continue
                break
            if sup.state is State.FAULT:
                break

    # --- step 6 ----------------------------------------------------------------------------

    def result(self) -> TrialResult:
        sup, sc = self.supervisor, self.scene
        assert sup is not None
        path = self._hole_path()
        dev = None
        if path is not None:
            try:
                dev = measure_hole(path, self.implant, self.phantom.volume)
            except DentnavError:  # no hole (an aborted trial): reported as not completed
                dev = None
        completed = sup.state is State.DONE and sup.abort_cause is None and dev is not None
        solved = [lg.tick_time for lg in self.logs if lg.tick_time > 0]
        sim = len(self.logs) * sc.world.dt
        reg = self.registration
        return TrialResult(
            deviation=dev,
            completed=completed,
            final_state=sup.state.value,
            transitions=[
                (tr.t - self.t_loop0, tr.to_state.value, tr.cause) for tr in sup.transitions
            ],
            handeye=self._handeye_figures(),
            registration={}
            if reg is None
            else {
                "fre_mm": reg.registration.fre * 1e3,
                "tre_entry_mm": float(
                    np.linalg.norm(
                        (
                            reg.T_ct_patient
                            @ invert(sc.T_ct_patient)
                            @ np.append(self.implant.entry, 1)
                        )[:3]
                        - self.implant.entry
                    )
                    * 1e3
                ),
                "jitter_mm": [float(j * 1e3) for j in reg.jitter_rms],
            },
            budget=error_budget(self, dev) if (self.config.budget and dev is not None) else {},
            sim_time=sim,
            wall_time=time.perf_counter() - self._wall0,
            loop_wall_time=self._loop_wall,
            realtime_factor=sim / self._loop_wall if self._loop_wall > 0 else math.nan,
            tick_us_median=float(np.median(solved) * 1e6) if solved else math.nan,
            frames=0 if self.tracked is None else self.tracked.frames,
            faults=[] if self.loop is None else list(self.loop.faults),
            retries=self.retries_used,
        )

    def _handeye_figures(self) -> dict[str, Any]:
        he, sc = self.handeye, self.scene
        if he is None:
            return {}
        from planning.se3 import rotation_distance

        d = he.summary()
        d["T_base_cam_error_mm"] = float(
            np.linalg.norm(he.T_base_cam[:3, 3] - sc.T_base_cam[:3, 3]) * 1e3
        )
        d["T_base_cam_error_deg"] = math.degrees(rotation_distance(he.T_base_cam, sc.T_base_cam))
        d["T_flange_tool_error_mm"] = float(
            np.linalg.norm(he.T_flange_tool[:3, 3] - sc.T_flange_tool[:3, 3]) * 1e3
        )
        d["T_flange_tool_error_deg"] = math.degrees(
            rotation_distance(he.T_flange_tool, sc.T_flange_tool)
        )
        return d

    def _hole_path(self) -> Array | None:
        """The TRUE tip path in ct from the first align tick on (the tip outside bone)."""
        first = next((i for i, lg in enumerate(self.logs) if lg.state is State.ALIGN), None)
        if first is None:
            return None
        return self.tip_ct[first:]

    def run(self) -> TrialResult:
        """Everything (module docstring)."""
        try:
            self.prepare()
            self.run_loop()
            return self.result()
        finally:
            self.close()

    def close(self) -> None:
        self.scene.close()


def _at(records: list[_Record], t: float) -> _Record:
    ts = np.array([r.t for r in records])
    return records[int(np.argmin(np.abs(ts - t)))]


def error_budget(trial: ClosedLoopTrial, dev: HoleDeviation) -> dict[str, float]:
    """Decompose the hole's deviation into its sources (mm, degrees).

    For the time the tip crossed the bone surface and the time it was deepest, the axis the
    controller used is compared with the same frames' axes computed with the true
    registration, the true hand-eye result, or both (the diagnostic chains of
    :class:`~robot.tracked_axis.TrackedAxis`), all expressed in the TRUE ct frame:

    * ``registration`` = used − true-registration chain; ``handeye`` = used − true-hand-eye
      chain (the tool calibration ``T_tool_tip = T_flange_tool⁻¹ T_flange_tip`` of eq. 1);
    * ``tracking`` = the tracking-only chain (both true) − the plan: camera noise, filter lag,
      latency, patient motion;
    * ``control`` = the drilled hole − the axis used at those ticks (what the arm did not
      follow of its reference; at the apex against the depth stop, ``depth_margin`` short of
      the used drill end — the margin itself is reported as ``depth_margin_mm``).

    Entry terms are lateral (⟂ the planned axis: the entry lies on the bone surface), apex terms
    3-D, angle terms between axes.  The terms add up (as vectors) to the hole's deviation up to
    their interaction.
    """
    rec = trial.records
    if "used" not in rec or not rec["used"]:
        return {}
    imp = trial.implant
    a = imp.axis
    path = trial.tip_ct
    ts = np.array([lg.t for lg in trial.logs])
    depth = (path - imp.entry) @ a
    k_apex = int(np.argmax(depth))
    k_entry = int(np.argmax(depth >= 0.0))
    t_e, t_a = ts[k_entry], ts[k_apex]

    def lat(v: Array) -> float:
        return float(np.linalg.norm(v - (v @ a) * a) * 1e3)

    used_e, used_a = _at(rec["used"], t_e), _at(rec["used"], t_a)
    axis_used = used_a.apex - used_e.entry
    out: dict[str, float] = {}
    for name, label in (
        ("true_registration", "registration"),
        ("true_handeye", "handeye"),
    ):
        if name in rec:
            re_, ra = _at(rec[name], t_e), _at(rec[name], t_a)
            out[f"{label}_entry_mm"] = lat(used_e.entry - re_.entry)
            out[f"{label}_apex_mm"] = float(np.linalg.norm(used_a.apex - ra.apex) * 1e3)
            out[f"{label}_angle_deg"] = math.degrees(angle_between(axis_used, ra.apex - re_.entry))
    if "tracking_only" in rec:
        re_, ra = _at(rec["tracking_only"], t_e), _at(rec["tracking_only"], t_a)
        out["tracking_entry_mm"] = lat(re_.entry - imp.entry)
        out["tracking_apex_mm"] = float(np.linalg.norm(ra.apex - imp.drill_end) * 1e3)
        out["tracking_angle_deg"] = math.degrees(angle_between(ra.apex - re_.entry, a))
    # control: the hole against the axis the controller used at those times
    out["control_entry_mm"] = lat(dev.entry_point - used_e.entry)
    # the intended apex: the depth stop, ``depth_margin`` short of the used drill end
    u = axis_used / np.linalg.norm(axis_used)
    stop = used_a.apex - trial.config.depth_margin * u
    out["control_apex_mm"] = float(np.linalg.norm(dev.apex_point - stop) * 1e3)
    out["depth_margin_mm"] = trial.config.depth_margin * 1e3
    out["control_angle_deg"] = math.degrees(
        angle_between(dev.apex_point - dev.entry_point, axis_used)
    )
    return out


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
    "run_trial",
]
