"""A simulated freehand drilling session under navigation (paper IV, Fig. 10–11).

Everything the dentist relies on goes through the real pipeline; only the world is
simulated:

1. **calibration** (:func:`navigation.sim.calibration.calibrate`, paper steps 6–10): pivot
   calibrations of the handpiece and the digitizer, PLM1..n digitized and registered, all
   on tracked rendered frames of the same world;
2. **the session** (:func:`run_session`): every camera frame (48 Hz) renders the TRUE
   handpiece and patient markers (:class:`~navigation.sim.world.SimWorld`), the tracker
   identifies them, the transform chain of eq. 1 with the *calibrated* values
   (:class:`~navigation.guidance.chain.TransformChain`) and :class:`~navigation.guidance.guide.Guide`
   give the guidance shown ``latency`` later; the simulated hand
   (:mod:`navigation.sim.hand`) acts on what is shown.  Hand and truth integrate at 240 Hz; the
   hand rests partly on the jaw (``jaw_coupling``) so it follows part of the patient's
   motion passively and the rest through the guidance;
3. **the outcome**: the TRUE tip path in the jaw (ct) frame, measured with
   :func:`planning.outcome.measure_hole` against the plan and the CT — the same measure as
   robot mode.

The trace (:class:`~navigation.sim.freehand_result.TraceFrame`, one per camera frame) carries
the tracked and the true tip in ct, the guidance and the phase, for the navigation display and
the demo's video; the outcome and its figures are
:class:`~navigation.sim.freehand_result.FreehandResult`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from navigation.guidance.chain import TransformChain
from navigation.guidance.navigator import MarkerFilter, Navigator, UncertaintyInputs
from navigation.sim.calibration import Calibration, CalibrationConfig, calibrate
from navigation.sim.freehand_result import FreehandResult, TraceFrame
from navigation.sim.hand import HandConfig, Phase, SimulatedHand, exp_so3, log_so3
from navigation.sim.world import SimWorld
from navigation.tracking.tracker import Tracker
from planning import se3
from planning.errors import GeometryError, InputError
from planning.outcome import measure_hole
from planning.se3 import Array

#: Shortest span [s] of the hand's pre-generated tremor and drift.
NOISE_SPAN = 61.0


class Occlusion(NamedTuple):
    """LEDs of ``role`` hidden from ``start`` to ``end`` [s] (``leds`` None = all)."""

    start: float
    end: float
    role: str = "tool"
    leds: tuple[int, ...] | None = None


@dataclass(frozen=True)
class FreehandConfig:
    """Session settings.  [s], [m], [rad], [Hz].

    camera_fps: camera rate; substeps: hand/truth steps per frame (48 × 5 = 240 Hz).
    latency: capture → display; latency_jitter: its per-frame jitter (uniform ±, seeded on
    its own stream so that 0 leaves every other draw as it was).  max_age: guidance older
    than this is stale.
    max_time: the session ends after this simulated time.
    stray: stray reflections per image.  occlusions: scheduled occlusions.
    jaw_coupling: fraction of the jaw's motion the resting hand follows passively.
    start_distance / start_lateral / start_tilt: the random start pose of the drill tip
    (back along the axis from the entry, sideways, tilted from the axis).
    calibration: how the handpiece / digitizer are calibrated and the fiducials digitized
    (:class:`~navigation.sim.calibration.CalibrationConfig`).
    bone_compliance / bend_length / bone_hu: inside bone the bur is guided by its own
    osteotomy — the tip's sideways motion off the hole's line is scaled by
    ``bone_compliance`` (1 = free) and the line bends toward the drill axis over
    ``bend_length`` of advance; bone is ≥ ``bone_hu`` in the CT.
    patient_filter / tool_filter: the display's pose filter of each marker
    (:class:`~navigation.guidance.navigator.MarkerFilter`; None = the raw pose).  The patient
    marker is filtered by default (it moves slowly: its rotation noise times the lever arm
    to the site was the display's largest error, 1.8 → 0.8 mm mean over 10 trials); the
    drill's is not (it moves fast).
    led_tolerance_spec: the markers' stated LED tolerance [m] (per-axis σ) that the display's
    uncertainty assumes — a maker's figure, kept apart from the world's true error.  Once the
    markers are characterised (``calibration.characterise_markers``) the tracker uses the
    characterised geometries and the display the characterisation's remaining LED error
    (:attr:`~navigation.sim.calibration.Calibration.led_tolerance`) instead.
    """

    camera_fps: float = 48.0
    substeps: int = 5
    latency: float = 0.020
    latency_jitter: float = 0.0
    max_age: float = 0.050
    max_time: float = 40.0
    stray: int = 0
    occlusions: tuple[Occlusion, ...] = ()
    jaw_coupling: float = 0.8
    start_distance: tuple[float, float] = (0.020, 0.035)
    start_lateral: float = 0.010
    start_tilt: tuple[float, float] = (math.radians(8.0), math.radians(18.0))
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    bone_compliance: float = 0.3
    bend_length: float = 0.008
    bone_hu: float = 300.0
    patient_filter: MarkerFilter | None = field(default_factory=MarkerFilter)
    tool_filter: MarkerFilter | None = None
    led_tolerance_spec: float = 0.05e-3

    def __post_init__(self) -> None:
        if not (math.isfinite(self.camera_fps) and 10 <= self.camera_fps <= 500):
            raise InputError(field="camera_fps", value=self.camera_fps, expected="10–500 Hz")
        if not (isinstance(self.substeps, int) and 1 <= self.substeps <= 50):
            raise InputError(field="substeps", value=self.substeps, expected="an integer 1–50")
        for name in ("latency", "latency_jitter", "max_age", "max_time", "jaw_coupling", "start_lateral",
                     "bend_length", "bone_compliance"):  # fmt: skip
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(field=name, value=v, expected="a finite value ≥ 0")
        if self.bone_compliance > 1 or self.bend_length <= 0:
            raise InputError(
                field="bone_compliance/bend_length",
                value=(self.bone_compliance, self.bend_length),
                expected="bone_compliance in [0, 1] and bend_length > 0 m",
            )
        if self.max_time <= 0 or self.max_age <= 0 or self.jaw_coupling > 1:
            raise InputError(
                field="max_time/max_age/jaw_coupling",
                value=(self.max_time, self.max_age, self.jaw_coupling),
                expected="max_time > 0, max_age > 0, jaw_coupling ≤ 1",
            )
        if not isinstance(self.calibration, CalibrationConfig):
            raise InputError(
                field="calibration", value=type(self.calibration).__name__,
                expected="a CalibrationConfig",
            )  # fmt: skip
        for occ in self.occlusions:
            if not isinstance(occ, Occlusion) or not occ.end > occ.start:
                raise InputError(
                    field="occlusions", value=occ, expected="Occlusion(start, end > start, ...)"
                )

    @property
    def dt(self) -> float:
        """Hand / truth integration step [s]."""
        return 1.0 / (self.camera_fps * self.substeps)


# --- session ----------------------------------------------------------------------------------


def _coupled(world: SimWorld, T_cam_ct: Array, c: float) -> Array:
    """The part ``c`` of the jaw's displacement (``T_cam_ct`` vs rest) in ``cam`` — what the
    hand resting on the jaw follows passively."""
    if c == 0.0 or world.motion.is_still:
        return np.eye(4)
    D = T_cam_ct @ se3.invert(world.T_cam_jaw0)
    C = np.eye(4)
    C[:3, :3] = exp_so3(c * log_so3(D[:3, :3]))
    C[:3, 3] = c * D[:3, 3]
    return C


class _BoneGuide:
    """The osteotomy guiding the bur (world physics, ground truth; ct frame [m]).

    Once the tip enters bone (CT ≥ ``bone_hu``) at ``e`` with the drill along ``a``, its
    position is ``e + s·a + κ·lateral`` (``s`` the advance along the hole line, ``lateral``
    the hand's offset from it, ``κ`` the compliance); the line turns toward the drill axis
    by ``Δs / bend_length`` as the hole deepens.  Leaving the hole (``s < 0``) frees it."""

    def __init__(self, world: SimWorld, cfg: FreehandConfig) -> None:
        self.volume = world.phantom.volume
        self.kappa = cfg.bone_compliance
        self.bend = cfg.bend_length
        self.bone_hu = cfg.bone_hu
        self.e: Array | None = None
        self.a = np.zeros(3)
        self.s_max = 0.0
        self._last: tuple[float, Array] | None = None

    def __call__(self, t: float, T_ct_tip: Array) -> Array:
        if self._last is not None and self._last[0] == t:
            return self._last[1]
        out = self._apply(T_ct_tip)
        self._last = (t, out)
        return out

    def _apply(self, T: Array) -> Array:
        if self.kappa >= 1.0:
            return T
        p, z = T[:3, 3], T[:3, 2]
        if self.e is None:
            if float(self.volume.sample(p[None, :])[0]) >= self.bone_hu:
                self.e, self.a, self.s_max = p.copy(), z.copy(), 0.0
            return T
        d = p - self.e
        s = float(d @ self.a)
        if s < 0.0:
            self.e = None
            return T
        if s > self.s_max:
            a = self.a + (s - self.s_max) / self.bend * (z - self.a)
            self.a = a / np.linalg.norm(a)
            self.s_max = s
        out = T.copy()
        out[:3, 3] = self.e + s * self.a + self.kappa * (d - s * self.a)
        return out


def start_pose(world: SimWorld, rng: np.random.Generator, config: FreehandConfig) -> Array:
    """A random start pose ``T_cam_tip`` of the drill (rest camera frame): back along the
    planned axis by ``start_distance``, sideways up to ``start_lateral``, tilted by
    ``start_tilt``, with every handpiece LED inside both images."""
    T_cam_tip_w = world.T_cam_jaw0 @ world.T_ct_tip_working()
    axis = T_cam_tip_w[:3, 2]
    for _ in range(200):
        d = rng.uniform(*config.start_distance)
        side = rng.normal(size=3)
        side -= (side @ axis) * axis
        side *= config.start_lateral * math.sqrt(rng.uniform()) / np.linalg.norm(side)
        perp = np.cross(axis, rng.normal(size=3))
        perp /= np.linalg.norm(perp)
        R = se3.from_rotvec(perp * rng.uniform(*config.start_tilt))[:3, :3]
        T = se3.make_transform(R @ T_cam_tip_w[:3, :3], T_cam_tip_w[:3, 3] - d * axis + side)
        leds = world.leds({"tool": world.T_cam_tool(T)})[0]
        pl, pr = world.rig.project(leds)
        if world.rig.left.in_image(pl, 20).all() and world.rig.right.in_image(pr, 20).all():
            return T
    raise GeometryError(
        field="start_distance", value=config.start_distance,
        expected="start poses that keep the handpiece marker in view",
    )  # fmt: skip


def _navigator(
    world: SimWorld, cfg: FreehandConfig, cal: Calibration, chain: TransformChain, tracker: Tracker
) -> Navigator:
    """The display's pipeline from what the system knows: the calibrated chain, the
    tracker's rig and noise model, the calibration's own uncertainty figures."""
    filters = {
        role: f
        for role, f in (("patient", cfg.patient_filter), ("tool", cfg.tool_filter))
        if f is not None
    }
    inputs = None
    if cal.tool_tip_cov is not None and cal.fiducial_fle is not None:
        inputs = UncertaintyInputs(
            cal.registration.points_ct, cal.fiducial_fle, cal.tool_tip_cov,
            cal.fiducial_common_ct, sigma_px=tracker.config.centroid_noise_px,
            led_tolerance=cfg.led_tolerance_spec if cal.led_tolerance is None
            else cal.led_tolerance,
            centroid_bias_px=cfg.calibration.centroid_bias_spec,
        )  # fmt: skip
    known = {**world.markers, **(cal.markers or {})}  # characterised, if they were
    markers = {"patient": known["patient"], "tool": known["tool"]}
    return Navigator(
        chain, float(world.implant.drill_depth), markers, tracker.rig,
        filters=filters, uncertainty=inputs, max_age=cfg.max_age,
    )  # fmt: skip


def run_session(
    world: SimWorld,
    config: FreehandConfig | None = None,
    hand: HandConfig | None = None,
    seed: int = 0,
    calibration: Calibration | None = None,
) -> FreehandResult:
    """One freehand drilling of ``world``'s planned implant (module docstring).

    ``hand`` defaults to :meth:`HandConfig.randomized` from ``seed``; ``calibration`` to
    :func:`calibrate` on the same world (seeded).  Deterministic for a seed.
    """
    if not isinstance(world, SimWorld):
        raise InputError(field="world", value=type(world).__name__, expected="a SimWorld")
    cfg = config or FreehandConfig()
    wall0 = time.perf_counter()
    rng = np.random.default_rng([int(seed), 0xF4EE])
    hand_cfg = hand or HandConfig.randomized(rng)
    cal = calibration or calibrate(world, rng, cfg.calibration)
    implant = world.implant
    chain = TransformChain(implant.T_ct_path, cal.T_ct_patient, cal.T_tool_tip)
    tracker = world.tracker(markers=cal.markers, led_tolerance=cal.led_tolerance)
    nav = _navigator(world, cfg, cal, chain, tracker)
    T_cam_tip0 = start_pose(world, rng, cfg)
    # tremor and drift for at least a minute, whatever max_time: a shorter session is then
    # the same session cut short (same seed → same hand)
    duration = max(cfg.max_time + 1.0, NOISE_SPAN)
    sim = SimulatedHand(T_cam_tip0, float(implant.drill_depth), hand_cfg, rng, cfg.dt, duration)
    n_patient, n_tool = world.marker_name("patient"), world.marker_name("tool")
    trace: list[TraceFrame] = []
    path: list[Array] = []
    tracked = 0

    bone = _BoneGuide(world, cfg)

    def true_tip(t: float) -> tuple[Array, Array]:
        """(T_ct_tip, T_cam_ct) at ``t``: the hand's pose, partly carried by the jaw,
        guided by the osteotomy."""
        T_cam_ct = world.T_cam_ct(t)
        C = _coupled(world, T_cam_ct, cfg.jaw_coupling)
        return bone(t, se3.invert(T_cam_ct) @ C @ sim.T_cam_tip(t)), T_cam_ct

    n_frames = math.floor(cfg.max_time * cfg.camera_fps)
    jitter = np.random.default_rng([int(seed), 0x717E]) if cfg.latency_jitter > 0 else None
    for k in range(n_frames):
        t = k / cfg.camera_fps
        T_ct_tip, T_cam_ct = true_tip(t)
        T_cam_tool = world.T_cam_tool(T_cam_ct @ T_ct_tip)
        occluded: dict[str, list[int]] = {}
        for occ in cfg.occlusions:
            if occ.start <= t < occ.end:
                n = world.markers[occ.role].n_leds
                occluded.setdefault(occ.role, []).extend(occ.leds or range(n))
        res = tracker.process(world.render(t, {"tool": T_cam_tool}, cfg.stray, occluded))
        patient, tool = res.markers[n_patient], res.markers[n_tool]
        delay = cfg.latency
        if jitter is not None:
            delay += float(jitter.uniform(-cfg.latency_jitter, cfg.latency_jitter))
        shown = nav.update(patient, tool, t + delay)
        g = shown.guidance
        tracked += g.valid
        p_shown = shown.poses["patient"]
        R_cam_path = chain.T_cam_path(p_shown.T_cam_marker) if p_shown.has_pose else None
        sim.see(t, t + delay, g, R_cam_path)
        trace.append(
            TraceFrame(
                t,
                None if g.T_path_tip is None else implant.T_ct_path @ g.T_path_tip,
                g,
                T_ct_tip,
                sim.phase.value,
                {"patient": patient, "tool": tool},
                shown.uncertainty,
            )
        )
        for _ in range(cfg.substeps):
            path.append(true_tip(sim.t)[0][:3, 3])
            sim.step()
        if sim.done:
            break
    path.append(true_tip(sim.t)[0][:3, 3])
    tip_path = np.asarray(path)
    try:
        deviation = measure_hole(tip_path, implant, world.phantom.volume)
    except GeometryError:
        deviation = None  # nothing drilled (e.g. tracking never came back)
    return FreehandResult(
        deviation=deviation,
        duration=sim.t,
        frames=len(trace),
        frames_tracked=tracked,
        frames_lost=len(trace) - tracked,
        trace=trace,
        tip_path_ct=tip_path,
        calibration=cal,
        phases=tuple((t, p.value) for t, p in sim.phase_log),
        hand=hand_cfg,
        completed=sim.phase is Phase.DONE,
        wall_time=time.perf_counter() - wall0,
        T_ct_path=implant.T_ct_path,
    )


__all__ = [
    "Calibration",
    "CalibrationConfig",
    "FreehandConfig",
    "FreehandResult",
    "Occlusion",
    "TraceFrame",
    "run_session",
    "start_pose",
]
