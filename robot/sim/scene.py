"""The robot-held drilling scene: PyBullet world, jaw phantom with its CT and plan, fixed camera.

:class:`RobotScene` assembles what a closed-loop trial needs and knows its ground truth:

* the :class:`~robot.sim.world.World` (arm + jaw phantom body, 1 kHz) with the patient's
  motion (a :class:`~navigation.sim.patient_motion.JawMotion`, default still, sampled for the
  1 kHz world by :class:`SampledMotion`);
* the synthetic CT phantom (:func:`planning.phantom.make_phantom`) placed on the jaw body:
  ``T_jaw_ct`` puts the plan's site-36 entry on the bone block's crest (the jaw frame's
  origin), the phantom's arch (ct y) along the jaw's x and its occlusal direction (ct z) up —
  so ``ct`` moves with the jaw and the hole is measured in it (:mod:`planning.outcome`);
* the fixed stereo camera at the layout's ``T_base_cam`` (:class:`~robot.sim.camera.LoopCamera`,
  0.1 px centroid noise) watching the tool marker (``T`` on the handpiece's ``tool`` link) and
  the patient marker (``L`` on the stent's ``patient`` link), tracked by the real
  :class:`~navigation.tracking.tracker.Tracker` at camera rate with latency
  (:class:`~robot.sim.camera.SimulatedPoseFeed`).

With an :class:`~navigation.sim.error_model.ErrorModel` (``errors``) the scene is built as a
real one would be: the arm PyBullet simulates is a perturbed copy of the URDF
(:func:`robot.sim.arm_errors.perturbed_arm`: joint zero offsets, link lengths, the drill's bur
length and axis) while the controller keeps the nominal model; the camera runs at the model's
``camera_fps`` with its latency and jitter, its clock offset and centroid noise (overriding
``config``'s); the markers are rendered as manufactured
(:func:`navigation.sim.as_built.manufactured`) while the tracker starts from their design; the
tracker's rig is the project's own stereo calibration of the true rig
(:func:`navigation.sim.as_built.calibrated_rig`); the stent is scanned and seated
(:func:`navigation.sim.stent_scan.scan_stent`): the registration is given the beads the CT
segmentation localised (:meth:`RobotScene.fiducial_points`) while the tip seats on the TRUE
beads as the stent sits at surgery.  Without, today's exact scene.

**Marker characterisation** (``characterise_markers``, on by default; the freehand
calibration's step, :mod:`navigation.sim.characterisation`, with its defaults but for the
fit's iteration limit, :data:`CHARACTERISE_FIT`): before the tracker and the camera worker
are built, the tool marker (held where the arm starts, above the entry) and the patient
marker (at its mounting) are each turned by hand in front of the camera
(:class:`~navigation.sim.characterisation.CharacterisationMotion`: 144 frames, up to 30°, at
the camera's rate), tracked by a tracker that knows the design, and their as-built geometry
characterised from the tracker's own triangulated points
(:func:`navigation.markers.characterise.characterise`, never the truth).  The scene's tracker
(in-process or in the worker), ``markers`` (the served uncertainty's, the hand-eye's) and the
patient filter's centroid then use the characterised geometry, and ``led_tolerance`` is the
characterisation's remaining LED error (the worst marker's per-axis σ), which the served
uncertainty uses instead of the maker's figure.  The motion is rendered by a camera of its
own (its own seeded stream), so the loop's frames are drawn as before.  Skipped without an
error model or when its ``led_position_error_mm`` is 0 (``--errors ideal``): the markers are
then their design and the scene stays exactly as it was.

The truth (``T_base_cam``, ``T_flange_tool``, ``T_ct_patient``, the jaw's pose, the tip — all
from PyBullet's link frames) is for the simulation and the error budget only; the controller
sees the camera's frames.  Units: m, s.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from navigation.markers.characterise import Characterisation
from navigation.markers.geometry import default_markers
from navigation.sim.characterisation import CharacterisationMotion
from navigation.sim.error_model import ErrorModel
from navigation.sim.patient_motion import JawMotion, PatientMotion
from navigation.sim.scene import DEFAULT_ROLES
from navigation.sim.stent_scan import StentScan, scan_stent
from navigation.tracking.tracker import Tracker, TrackerConfig
from navigation.vision.camera import bumblebee2
from planning.errors import InputError
from planning.phantom import Phantom, make_phantom
from planning.se3 import Array, invert, make_transform
from robot.sim.arm_errors import ArmPerturbation, perturbed_arm
from robot.sim.camera import LoopCamera, MarkerScene, Occlusion, SimulatedPoseFeed
from robot.sim.scene_characterisation import CHARACTERISED_ROLES, characterise_scene_markers
from robot.sim.world import World

#: ct axes in the jaw frame: ct x (buccal) → −y, ct y (along the arch) → x, ct z (up) → z.
R_JAW_CT = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


class SampledMotion(JawMotion):
    """A :class:`JawMotion` at the world's 1 kHz: ``motion`` sampled on a ``grid`` [s]
    (5 ms) and interpolated linearly in between (translation and rotation vector).  The error
    is below ``a·grid²/8`` — 2 µm for a 1 mm jerk in 0.1 s, far less for breathing and drift.

    ``motion`` may be replaced while the world runs (a trial's jerk is injected so)."""

    def __init__(self, motion: JawMotion, grid: float = 5e-3) -> None:
        if not (math.isfinite(grid) and 0.0 < grid <= 0.02):
            raise InputError(field="grid", value=grid, expected="in (0, 0.02] s")
        self.grid = float(grid)
        self.motion = motion

    @property
    def motion(self) -> JawMotion:
        return self._motion

    @motion.setter
    def motion(self, value: JawMotion) -> None:
        if not isinstance(value, JawMotion):
            raise InputError(field="motion", value=type(value).__name__, expected="a JawMotion")
        self._motion = value
        self.center = value.center
        self._still = value.is_still
        self._rotates = value.rotates
        self._k: int | None = None
        self._knots: tuple = ()

    def _at(self, t: float) -> tuple[float, Array, Array, Array, Array]:
        """Interpolation fraction and the knots ``(p0, r0, p1, r1)`` around ``t`` [s]."""
        k = math.floor(t / self.grid)
        if k != self._k:
            t0, t1 = k * self.grid, (k + 1) * self.grid
            m = self._motion
            self._knots = (m.translation(t0), m.rotation(t0), m.translation(t1), m.rotation(t1))
            self._k = k
        return (t / self.grid - k, *self._knots)

    def rotation(self, t: float) -> Array:
        f, _, r0, _, r1 = self._at(t)
        return r0 + f * (r1 - r0)

    def translation(self, t: float) -> Array:
        f, p0, _, p1, _ = self._at(t)
        return p0 + f * (p1 - p0)

    @property
    def is_still(self) -> bool:
        return self._still

    @property
    def rotates(self) -> bool:
        return self._rotates

    def T_world_jaw(self, t: float) -> Array:
        if self._still:
            return np.eye(4)
        return super().T_world_jaw(t)


def phantom_on_jaw(phantom: Phantom) -> Array:
    """``T_jaw_ct``: the phantom's ct frame on the jaw body (module docstring)."""
    entry = phantom.plan.implant().entry
    return make_transform(R_JAW_CT, -R_JAW_CT @ entry)


@dataclass(frozen=True)
class SceneConfig:
    """Camera and tracking of the scene: ``fps`` [Hz], ``latency`` [s], ``centroid_noise_px``,
    ``stray`` reflections per image, the marker ``roles``, the world's joint ``mode`` and
    ``worker``: render and track in a worker process (:mod:`robot.sim.camera_worker`)."""

    fps: float = 60.0
    latency: float = 0.02
    centroid_noise_px: float = 0.1
    stray: int = 0
    roles: tuple[tuple[str, str], ...] = (
        ("tool", DEFAULT_ROLES["tool"]),
        ("patient", DEFAULT_ROLES["patient"]),
    )
    mode: str = "servo"
    worker: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.centroid_noise_px) and 0 <= self.centroid_noise_px <= 5):
            raise InputError(
                field="centroid_noise_px", value=self.centroid_noise_px, expected="0–5 px"
            )


class RobotScene:
    """See the module docstring.

    Parameters
    ----------
    motion: the patient's motion (default still), rotations about ``motion.center`` in the
        jaw frame.
    phantom: CT + plan (default :func:`make_phantom`).
    config: camera / tracking settings.
    seed: seeds the camera noise.
    occlusions: LED occlusions of the camera feed (tests, fault injection).
    q0: the arm's initial configuration (default the layout's ready pose).
    T_jaw_ct: where the ct frame sits on the jaw (default :func:`phantom_on_jaw`).
    errors: the error model applied (module docstring; default none: the exact scene).
    characterise_markers: characterise the tool and patient markers before tracking
        (module docstring; only with an error model whose ``led_position_error_mm`` > 0).

    After construction: ``design_markers`` (role → the design), ``true_markers`` (as
    manufactured: what the camera renders), ``markers`` (what the tracker knows: the
    characterised geometry, else the design), ``characterisation`` (role →
    :class:`~navigation.markers.characterise.Characterisation`, or ``None``) and
    ``led_tolerance`` (the characterisation's remaining per-axis LED σ [m], the worst
    marker's, or ``None``: not characterised — the maker's tolerance applies).
    """

    def __init__(
        self,
        motion: JawMotion | None = None,
        phantom: Phantom | None = None,
        config: SceneConfig | None = None,
        *,
        seed: int = 0,
        occlusions: Sequence[Occlusion] = (),
        q0: Array | None = None,
        T_jaw_ct: Array | None = None,
        errors: ErrorModel | None = None,
        characterise_markers: bool = True,
    ) -> None:
        if not isinstance(characterise_markers, bool):
            raise InputError(
                field="characterise_markers", value=characterise_markers,
                expected="True or False",
            )  # fmt: skip
        self.config = config or SceneConfig()
        c = self.config
        self.errors = errors
        fps, latency, jitter, noise = c.fps, c.latency, 0.0, c.centroid_noise_px
        self.arm: ArmPerturbation | None = None
        if errors is not None:
            from navigation.sim.as_built import calibrated_rig, manufactured

            fps, latency = errors.camera_fps, errors.latency_ms * 1e-3
            jitter, noise = errors.latency_jitter_ms * 1e-3, errors.centroid_noise_px
            self.arm = perturbed_arm(
                np.random.default_rng([seed, 0xA2E]),
                joint_offset=math.radians(errors.joint_offset_deg),
                link_length_error=errors.link_length_error_mm * 1e-3,
                bur_length_error=errors.bur_length_error_mm * 1e-3,
                tool_axis_error=math.radians(errors.tool_axis_error_deg),
            )
        # still by default; closed_loop superposes a trial's jerk on whatever motion is given
        self.motion = motion or PatientMotion.still()
        self.phantom = phantom or make_phantom()
        self.T_jaw_ct = phantom_on_jaw(self.phantom) if T_jaw_ct is None else T_jaw_ct
        #: the stent as scanned and seated (``None`` without an error model: exact)
        self.stent: StentScan | None = None
        if errors is not None:
            self.stent = scan_stent(self.phantom.plan.fiducials, errors, [seed, 0xC7])
        self.world = World(
            jaw_motion=SampledMotion(self.motion), mode=c.mode, q0=q0,
            arm_urdf=None if self.arm is None else self.arm.urdf,
        )  # fmt: skip
        w = self.world
        self.rig = bumblebee2()
        self.camera = LoopCamera(self.rig, seed=seed, centroid_noise_px=noise)
        geoms = {m.name: m for m in default_markers()}
        self.roles = dict(c.roles)
        for role in ("tool", "patient"):
            if role not in self.roles:
                raise InputError(field="roles", value=sorted(self.roles), expected=f"a {role!r}")
        self.markers = {role: geoms[name] for role, name in self.roles.items()}
        #: the markers' design (what the tracker starts from)
        self.design_markers = dict(self.markers)
        #: the markers as manufactured (what the camera sees)
        self.true_markers = dict(self.markers)
        #: the rig the tracker is given (the renderer's, or the project's calibration of it)
        self.tracker_rig = self.rig
        if errors is not None:
            rng = np.random.default_rng([seed, 0x1ED5])
            sigma = errors.led_position_error_mm * 1e-3
            self.true_markers = {r: manufactured(g, sigma, rng) for r, g in self.markers.items()}
            if errors.stereo_calibration == "calibrated":
                self.tracker_rig = calibrated_rig(
                    self.rig, seed % 2**32, errors.calibration_pairs, errors.board_scale_error
                )
        self.scene = MarkerScene(self.camera, self.true_markers)
        tcfg = TrackerConfig(centroid_noise_px=max(noise, 0.05))
        self.characterisation: dict[str, Characterisation] | None = None
        self.led_tolerance: float | None = None
        if characterise_markers and errors is not None and errors.led_position_error_mm > 0:
            self._characterise(seed, fps, tcfg)
        self.tracker = Tracker(self.tracker_rig, list(self.markers.values()), tcfg)
        self.worker = None
        if c.worker:
            from robot.sim.camera_worker import CameraWorker

            self.worker = CameraWorker(
                self.rig, self.markers, self.roles, seed=seed,
                centroid_noise_px=noise, tracker=tcfg,
                true_markers=self.true_markers, tracker_rig=self.tracker_rig,
            )  # fmt: skip
        self.feed = SimulatedPoseFeed(
            self.scene,
            self.tracker,
            {"tool": lambda: w.link_pose("tool"), "patient": lambda: w.jaw_pose("patient")},
            w.layout.T_base_cam,
            self.roles,
            fps=fps,
            latency=latency,
            occlusions=occlusions,
            stray=c.stray,
            worker=self.worker,
            latency_jitter=jitter,
            seed=seed,
            clock_offset=0.0 if errors is None else errors.camera_clock_offset_ms * 1e-3,
        )
        T_jaw = w.jaw_pose("jaw")
        #: TRUE registration: the patient marker in ct
        self.T_ct_patient = invert(self.T_jaw_ct) @ invert(T_jaw) @ w.jaw_pose("patient")
        #: TRUE tool-marker pose on the flange
        self.T_flange_tool = invert(w.link_pose("flange")) @ w.link_pose("tool")
        #: the patient marker's LED centroid in its frame (the tracking filter's point)
        self.patient_centroid = self.markers["patient"].leds.mean(axis=0)

    def _characterise(self, seed: int, fps: float, tcfg: TrackerConfig) -> None:
        """The markers characterised (module docstring): ``markers``, ``characterisation``
        and ``led_tolerance`` set."""
        w = self.world
        T_cam_base = invert(w.layout.T_base_cam)
        working = {  # where each marker works: the tool where the arm starts, above the entry
            "tool": T_cam_base @ w.link_pose("tool"),
            "patient": T_cam_base @ w.jaw_pose("patient"),
        }
        motion = CharacterisationMotion(camera_fps=fps)
        # a camera of its own: the loop's (and the worker's) frames are drawn as before
        cam_seed = int(np.random.default_rng([seed, 0xC4A8]).integers(2**63))
        camera = LoopCamera(
            self.rig, seed=cam_seed, centroid_noise_px=self.camera.centroid_noise_px
        )
        shown = MarkerScene(camera, {r: self.true_markers[r] for r in CHARACTERISED_ROLES})
        tracker = Tracker(self.tracker_rig, list(self.design_markers.values()), tcfg)
        t0 = -len(CHARACTERISED_ROLES) * motion.frames / motion.camera_fps - 1.0  # before all
        chars = characterise_scene_markers(
            shown, tracker, self.design_markers, working, motion,
            np.random.default_rng([seed, 0xC4A7]), t0, self.config.stray,
        )  # fmt: skip
        self.characterisation = chars
        self.markers = {**self.markers, **{r: c.geometry for r, c in chars.items()}}
        self.led_tolerance = max(c.tolerance for c in chars.values())

    # --- truth ---------------------------------------------------------------------------

    @property
    def T_base_cam(self) -> Array:
        """TRUE camera pose in ``base``."""
        return self.world.layout.T_base_cam

    def T_base_ct(self) -> Array:
        """TRUE ct (jaw) frame in ``base`` now."""
        return self.world.T_base_jaw @ self.T_jaw_ct

    def T_base_ct_at(self, t: float) -> Array:
        """TRUE ct frame in ``base`` at time ``t`` [s] (from the motion model)."""
        return self.world.layout.T_base_jaw @ self.world.jaw_motion.T_world_jaw(t) @ self.T_jaw_ct

    def fiducial_points(self, names: Sequence[str]) -> tuple[Array, Array]:
        """For the beads ``names``: (where the tip really seats — the TRUE beads at surgery,
        reseated — and the plan's coordinates the registration is given — the CT's
        localisation), each (n, 3) [m, ct]; both the phantom's plan without a stent scan."""
        plan = self.phantom.plan
        for n in names:
            if n not in plan.fiducials:
                raise InputError(field="fiducial", value=n, expected=" / ".join(plan.fiducials))
        if self.stent is None:
            pts = np.stack([plan.fiducials[n] for n in names])
            return pts, pts.copy()
        seat = self.stent.at_surgery
        return (
            np.stack([seat[n] for n in names]),
            np.stack([self.stent.localised_ct[n] for n in names]),
        )

    def tip_in_ct(self) -> Array:
        """TRUE drill-tip position [m] in ct now (PyBullet's link frame)."""
        T = invert(self.T_base_ct()) @ self.world.link_pose("tip")
        return T[:3, 3]

    def close(self) -> None:
        if self.worker is not None:
            self.worker.close()
            self.worker = None
        self.world.close()
        if self.arm is not None:
            shutil.rmtree(self.arm.urdf.parent, ignore_errors=True)

    def __enter__(self) -> RobotScene:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = [
    "R_JAW_CT",
    "RobotScene",
    "SampledMotion",
    "SceneConfig",
    "phantom_on_jaw",
]
