"""Simulated calibration of the navigation chain on one :class:`SimWorld` (paper IV, steps 6–10).

The values of eq. 1 that are not tracked every frame — the drill tip in the handpiece
marker (``T_tool_tip``) and the registration (``T_ct_patient``) — are *estimated* the way
the procedure does, from tracked rendered frames (no ground truth in them):

* **marker characterisation** (``characterise_markers``, on by default,
  :mod:`navigation.sim.characterisation`): each marker shown to the camera in several
  orientations, its as-built LED geometry estimated from the tracker's own points
  (:func:`navigation.markers.characterise.characterise`); the tracker uses the
  characterised geometries from then on, and its refit and the display's uncertainty the
  characterisation's remaining LED error instead of the maker's tolerance;
* **pivot calibrations** (eq. 3, :func:`navigation.calibration.pivot.calibrate_pivot`): the handpiece,
  then the digitizer, pivoted in a divot beside the jaw (random tilts and roll up to
  ``pivot_tilt``); the drill *axis* comes from the handpiece's design, off the true axis
  by a mounting error of ``tool_axis_error`` (a pivot fixes the tip position only);
* **digitization** (eq. 2, :class:`navigation.calibration.digitize.Digitizer`): the digitizer held on
  each fiducial PLM1..n (its tip placed with a per-axis error ``digitization_error``, the
  pen tilted at random), ``digitize_frames`` frames averaged;
* **registration** (:class:`navigation.calibration.registration.Registration`) of the digitized points
  to the plan's CT fiducials — the beads localised in the CT when the world has a scanned
  stent (:attr:`SimWorld.stent`), while the digitizer seats on the TRUE beads at surgery
  (:meth:`SimWorld.fiducial_truth`: reseated).  The FLE the uncertainty is given adds the CT
  segmentation's own estimate to the digitization's, and the stent's stated reseating
  repeatability enters the error all fiducials share.  So does the patient marker's pose
  error from its spot centroids' bias (:data:`~navigation.guidance.navigator.CENTROID_BIAS_PX`,
  pixel-locking): the jaw holds still against the pixel grid while the fiducials are
  digitized, so every fiducial is measured through the same patient-pose error, which the
  registration absorbs whole and carries to the site; the digitizer's own at each fiducial
  is the same over that fiducial's window and enters its FLE unaveraged.  (In the ideal
  world this was the display's unexplained constant error: 0.2–0.3 mm at the site from
  ~0.15° of patient-marker tilt, issue 13.)

:class:`Calibration` also reports how far the estimates are from the world's truth (tip
error, axis error, target registration error at the planned entry) for error budgets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from navigation.calibration.digitize import Digitizer, tip_in_patient
from navigation.calibration.pivot import PivotResult, calibrate_pivot
from navigation.calibration.registration import Registration
from navigation.guidance.navigator import CENTROID_BIAS_PX, centroid_bias_covariance
from navigation.guidance.uncertainty import pivot_covariance
from navigation.markers.characterise import Characterisation
from navigation.markers.geometry import MarkerGeometry
from navigation.markers.pose import MarkerPose
from navigation.sim.characterisation import ROLES, CharacterisationMotion, characterise_markers
from navigation.sim.world import SimWorld
from navigation.tracking.pose_covariance import point_covariance, pose_covariance, used_leds_cam
from navigation.tracking.pose_refine import RayNoise
from planning import se3
from planning.errors import CalibrationError, InputError
from planning.se3 import Array


@dataclass(frozen=True)
class CalibrationConfig:
    """camera_fps: frame rate of the calibration frames [Hz]; stray: reflections per image.
    pivot_frames / pivot_tilt [rad]: frames and tilt of each pivot calibration.
    digitize_frames: frames averaged per fiducial (of 1.5 times as many held, the
    consistent ones); digitization_error: per-axis σ [m] of placing the digitizer tip on a fiducial;
    pen_tilt: the pen's tilt [rad] from the working direction (one hold for all fiducials); max_motion: the digitizer's jitter limit [m];
    tool_axis_error: angle [rad] between the design and the true drill axis.
    seating_spec: the per-axis σ [m] of seating the digitizer on a fiducial that the
    *estimator* assumes (the digitizer's stated repeatability; the simulated error is
    ``digitization_error``, kept apart so that the uncertainty model never reads the truth).
    characterise_markers: characterise every marker before the pivots (module docstring);
    characterise_frames / characterise_tilt [rad]: frames per marker and the largest tilt
    of the motion (:class:`~navigation.sim.characterisation.CharacterisationMotion`, whose
    defaults and their sources these are).
    centroid_bias_spec: the per-axis σ [px] of a spot centroid's bias the *estimator*
    assumes (:data:`~navigation.guidance.navigator.CENTROID_BIAS_PX`, its default and
    source): the registration's shared and per-fiducial terms (module docstring) and the
    display's (:class:`~navigation.guidance.navigator.UncertaintyInputs`)."""

    camera_fps: float = 48.0
    stray: int = 0
    pivot_frames: int = 60
    pivot_tilt: float = math.radians(25.0)
    digitize_frames: int = 36
    digitization_error: float = 0.10e-3
    pen_tilt: float = math.radians(5.0)
    max_motion: float = 20e-3
    tool_axis_error: float = math.radians(0.25)
    seating_spec: float = 0.10e-3
    characterise_markers: bool = True
    characterise_frames: int = CharacterisationMotion.frames
    characterise_tilt: float = CharacterisationMotion.tilt
    centroid_bias_spec: float = CENTROID_BIAS_PX

    def __post_init__(self) -> None:
        if not isinstance(self.characterise_markers, bool):
            raise InputError(
                field="characterise_markers", value=self.characterise_markers,
                expected="True or False",
            )  # fmt: skip
        self.motion()  # checks characterise_frames / characterise_tilt
        if not (isinstance(self.pivot_frames, int) and 10 <= self.pivot_frames <= 10000):
            raise InputError(field="pivot_frames", value=self.pivot_frames, expected="10–10000")
        if not (isinstance(self.digitize_frames, int) and 1 <= self.digitize_frames <= 1000):
            raise InputError(field="digitize_frames", value=self.digitize_frames, expected="1–1000")
        for name in ("camera_fps", "pivot_tilt", "max_motion", "pen_tilt"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError(field=name, value=v, expected="a finite value > 0")
        for name in ("digitization_error", "tool_axis_error", "seating_spec",
                     "centroid_bias_spec"):  # fmt: skip
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(field=name, value=v, expected="a finite value ≥ 0")

    def motion(self) -> CharacterisationMotion:
        """The characterisation motion of these settings."""
        return CharacterisationMotion(
            self.characterise_frames, self.characterise_tilt, self.camera_fps
        )


class Calibration(NamedTuple):
    """The calibrated values of eq. 1 and their quality.

    T_tool_tip: calibrated drill tip in the handpiece marker frame [m].
    T_ct_patient: registration [m].
    tool_pivot, digitizer_pivot: the pivot calibrations (RMS, spread, verdict).
    registration: the paired-point registration (FRE).
    tip_error: |calibrated − true tip| [m]; axis_error: calibrated vs true drill axis [rad];
    target_error: true registration error at the planned entry [m].
    frames: camera frames tracked for the calibration.
    tool_tip_cov: covariance (3×3) [m²] of the tool tip offset from its pivot fit.
    fiducial_fle: the estimated independent localisation error of each digitized fiducial,
    3-D RMS [m] (the seating spec and the window's averaged jitter).
    fiducial_common_ct: covariance (3×3, ``ct``) [m²] of the error all fiducials share (the
    digitizer's tip calibration, seen through the pen's hold, and the stent's stated
    reseating at the planned entry).
    ct_fle: the CT segmentation's estimated FLE, 3-D RMS over the beads [m] (0: exact).
    stent: the world's stent figures (:meth:`StentScan.to_dict`; truth, for budgets).
    markers: role → the geometry the tracker was given from the characterisation on
    (``None``: the design; :mod:`navigation.sim.characterisation`).
    characterisation: role → the marker's characterisation (``None``: not characterised).
    led_tolerance: the characterised LEDs' remaining per-axis σ [m], the worst marker's
    (``None``: not characterised — the maker's tolerance applies).
    """

    T_tool_tip: Array
    T_ct_patient: Array
    tool_pivot: PivotResult
    digitizer_pivot: PivotResult
    registration: Registration
    tip_error: float
    axis_error: float
    target_error: float
    frames: int
    tool_tip_cov: Array | None = None
    fiducial_fle: float | None = None
    fiducial_common_ct: Array | None = None
    ct_fle: float = 0.0
    stent: dict[str, Any] | None = None
    markers: dict[str, MarkerGeometry] | None = None
    characterisation: dict[str, Characterisation] | None = None
    led_tolerance: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """Figures in file units (mm, degrees)."""
        return {
            "tool_pivot_rms_mm": self.tool_pivot.rms * 1e3,
            "digitizer_pivot_rms_mm": self.digitizer_pivot.rms * 1e3,
            "fre_mm": self.registration.fre * 1e3,
            "fre_per_fiducial_mm": {
                n: float(v * 1e3)
                for n, v in zip(self.registration.names, self.registration.fre_per_fiducial)
            },
            "fiducial_fle_mm": None if self.fiducial_fle is None else self.fiducial_fle * 1e3,
            "ct_fle_mm": self.ct_fle * 1e3,
            **({} if self.stent is None else {"stent": self.stent}),
            "tip_error_mm": self.tip_error * 1e3,
            "axis_error_deg": math.degrees(self.axis_error),
            "target_registration_error_mm": self.target_error * 1e3,
            "frames": self.frames,
            **(
                {}
                if self.characterisation is None
                else {
                    "characterisation": {
                        role: {
                            k: v
                            for k, v in c.to_dict().items()
                            if k not in ("change_mm", "residual_rms_mm")
                        }
                        for role, c in self.characterisation.items()
                    }
                }
            ),
        }


def _track_role(world: SimWorld, tracker: Any, t: float, poses: dict[str, Array], role: str,
                stray: int = 0) -> tuple[MarkerPose, MarkerPose]:  # fmt: skip
    res = tracker.process(world.render(t, poses, stray))
    return res.markers[world.marker_name("patient")], res.markers[world.marker_name(role)]


def _characterised_floor(seen: list[MarkerPose], char: Characterisation, tracker: Any,
                         tip: Array) -> Array:  # fmt: skip
    """Covariance (3×3, marker frame) [m²] of the tip ``tip`` [m, marker] from the
    characterised LEDs' remaining error (``char.covariance``): in each pose the tracker's
    refit (its weights) turns that error into a pose error carried to the tip
    (:func:`~navigation.tracking.pose_covariance.pose_covariance`'s sandwich), averaged
    over the poses.  It changes with the view, as the design's offsets did, but is a few
    hundredths of a millimetre."""
    fit = tracker.refiner.noise
    leds = char.geometry.leds
    out = np.zeros((3, 3))
    for mp in seen:
        R, t = mp.T_cam_marker[:3, :3], mp.T_cam_marker[:3, 3]
        p = leds @ R.T + t
        C = np.einsum("ij,njk,lk->nil", R, char.covariance, R)
        cov_cam = point_covariance(pose_covariance(p, fit.weights(p), C), R @ tip + t)
        out += R.T @ cov_cam @ R
    return out / len(seen)


def _pivot(world: SimWorld, tracker: Any, role: str, rng: np.random.Generator,
           cfg: CalibrationConfig, t0: float,
           char: Characterisation | None = None) -> tuple[PivotResult, Array, float]:  # fmt: skip
    poses = world.pivot_poses(role, cfg.pivot_frames, rng, cfg.pivot_tilt)
    seen = []
    for k, T in enumerate(poses):
        t = t0 + k / cfg.camera_fps
        _, mp = _track_role(world, tracker, t, {role: T}, role, cfg.stray)
        if mp.has_pose:
            seen.append(mp)
    if len(seen) < 10:
        raise CalibrationError(
            field=f"{role} pivot frames tracked", value=len(seen), expected="≥ 10"
        )
    result = calibrate_pivot(seen, "algebraic")
    R = np.stack([mp.T_cam_marker[:3, :3] for mp in seen])
    # white residuals average over the poses (pivot_covariance); residuals from a bias that
    # changes smoothly with the view (markers as manufactured) do not: their per-axis
    # variance is a floor on the tip's.  A characterised marker leaves no such bias in the
    # residuals (their RMS is the noise model's in 4 seeded campaign worlds): its floor is the
    # characterisation's own remaining error
    if char is None:
        floor = (result.rms**2 / 3.0) * np.eye(3)
    else:
        floor = _characterised_floor(seen, char, tracker, result.tip_offset)
    cov = pivot_covariance(R, result.rms) + floor
    return result, cov, t0 + len(poses) / cfg.camera_fps


def _bias_at(mp: MarkerPose, geom: MarkerGeometry, tracker: Any, bias: RayNoise,
             point_marker: Array) -> Array:  # fmt: skip
    """Covariance (3×3, ``cam``) [m²] of ``point_marker`` [m, marker frame] carried by the
    tracked pose ``mp`` of ``geom`` when its spot centroids are off by ``bias``
    (:func:`~navigation.guidance.navigator.centroid_bias_covariance` with the tracker's
    refit weights)."""
    leds = used_leds_cam(mp, geom)
    cov = centroid_bias_covariance(leds, tracker.refiner.noise.weights(leds), bias)
    return point_covariance(cov, se3.apply(mp.T_cam_marker, point_marker))


def _consistent(
    frames: list[tuple[MarkerPose, MarkerPose]], p_dtip: Array, k: float = 3.0
) -> list[tuple[MarkerPose, MarkerPose]]:
    """The frames whose eq.-2 point lies within ``k`` robust SDs (1.4826 MAD) of the median
    point — the digitizing software's rejection of misidentified frames."""
    if not frames:
        return []
    Tp = np.stack([p.T_cam_marker for p, _ in frames])
    Td = np.stack([d.T_cam_marker for _, d in frames])
    pts = np.atleast_2d(tip_in_patient(Tp, Td, p_dtip))
    r = np.linalg.norm(pts - np.median(pts, axis=0), axis=1)
    limit = k * 1.4826 * float(np.median(r)) + 1e-6
    return [f for f, ri in zip(frames, r) if ri <= limit]


def _centroid_bias_terms(
    holds: list[tuple[MarkerPose, MarkerPose]],
    T_ct_patient: Array,
    target_ct: Array,
    markers: dict[str, MarkerGeometry],
    tracker: Any,
    p_dtip: Array,
    sigma_px: float,
) -> tuple[Array, float]:
    """The registration's terms from the spot centroids' bias (module docstring):
    ``(common [m², 3×3, ct], fle² [m², 3-D])``.  ``common``: the patient pose's bias at the
    digitizing carried to ``target_ct`` (the registration absorbs it whole), averaged over
    the fiducials' ``holds``; ``fle²``: the mean 3-D variance of the digitizer tip's bias in
    the patient frame, independent from one fiducial to the next."""
    if sigma_px <= 0 or not holds:
        return np.zeros((3, 3)), 0.0
    bias = RayNoise(tracker.rig, sigma_px)
    target_pat = se3.apply(se3.invert(T_ct_patient), target_ct)
    common = np.zeros((3, 3))
    fle2 = 0.0
    for pat, dig in holds:
        R_ct_cam = T_ct_patient[:3, :3] @ pat.T_cam_marker[:3, :3].T
        c = _bias_at(pat, markers["patient"], tracker, bias, target_pat)
        common += R_ct_cam @ c @ R_ct_cam.T
        fle2 += float(np.trace(_bias_at(dig, markers["digitizer"], tracker, bias, p_dtip)))
    return common / len(holds), fle2 / len(holds)


def calibrate(
    world: SimWorld,
    rng: np.random.Generator,
    config: CalibrationConfig | None = None,
    t0: float = -30.0,
) -> Calibration:
    """Pivot-calibrate the handpiece and the digitizer, digitize PLM1..n and register, all
    on tracked rendered frames of ``world`` taken from ``t0`` [s] (module docstring).

    Raises :class:`CalibrationError` when too few frames are tracked and the errors of
    :mod:`navigation.calibration.pivot` / :mod:`navigation.calibration.registration` on degenerate data."""
    cfg = config or CalibrationConfig()
    tracker = world.tracker()
    chars = markers = led_tolerance = None
    frames = 0
    if cfg.characterise_markers:
        # its own stream: the pivots' and the digitizing's draws stay as they were
        motion_rng = np.random.default_rng([int(world.seed), 0xC4A7])
        motion = cfg.motion()
        start = t0 - len(ROLES) * motion.frames / motion.camera_fps  # just before the pivots
        chars, _ = characterise_markers(world, tracker, motion, motion_rng, start, cfg.stray)
        frames = len(chars) * motion.frames
        markers = {role: c.geometry for role, c in chars.items()}
        led_tolerance = max(c.tolerance for c in chars.values())
        tracker = world.tracker(markers=markers, led_tolerance=led_tolerance)
    chars_ = chars or {}
    tool_pivot, tool_cov, t = _pivot(world, tracker, "tool", rng, cfg, t0, chars_.get("tool"))
    dig_pivot, dig_cov, t = _pivot(
        world, tracker, "digitizer", rng, cfg, t, chars_.get("digitizer")
    )
    frames += 2 * cfg.pivot_frames
    # the drill axis from the design: the true axis off by the mounting error
    z_true = world.T_tool_tip[:3, 2]
    perp = np.cross(z_true, rng.normal(size=3))
    perp /= np.linalg.norm(perp)
    tilt = se3.from_rotvec(perp * cfg.tool_axis_error)[:3, :3]
    z_design = tilt @ z_true
    T_tool_tip = se3.frame_from_z(z_design, tool_pivot.tip_offset, world.T_tool_tip[:3, 0])
    # digitize the fiducials (eq. 2) and register
    plan = world.phantom.plan
    names = plan.fiducial_names
    digitizer = Digitizer(
        dig_pivot.tip_offset, window=cfg.digitize_frames, max_motion=cfg.max_motion
    )
    pen_seed = int(rng.integers(2**32))  # the surgeon holds the pen the same way each time
    measured = []
    jitter2: list[float] = []
    R_patient_dig = np.eye(3)
    holds: list[tuple[MarkerPose, MarkerPose]] = []  # each fiducial's first kept frame
    for name in names:
        placed = world.fiducial_truth(name) + rng.normal(0.0, cfg.digitization_error, 3)
        frames_seen: list[tuple[MarkerPose, MarkerPose]] = []
        for _ in range(3 * cfg.digitize_frames // 2):  # hold 1.5 windows, keep consistent ones
            T_dig = world.digitizer_pose_at(
                placed, t, np.random.default_rng(pen_seed), cfg.pen_tilt
            )
            pat, dig = _track_role(world, tracker, t, {"digitizer": T_dig}, "digitizer", cfg.stray)
            t += 1.0 / cfg.camera_fps
            frames += 1
            if pat.has_pose and dig.has_pose:
                frames_seen.append((pat, dig))
        kept = _consistent(frames_seen, dig_pivot.tip_offset)[: cfg.digitize_frames]
        if len(kept) < cfg.digitize_frames:
            raise CalibrationError(
                field=f"digitizing {name}", value=f"{len(kept)} consistent frames",
                expected=f"{cfg.digitize_frames}",
            )  # fmt: skip
        digitizer.reset()
        for pat, dig in kept:
            digitizer.add(pat, dig)
        got = digitizer.result()
        measured.append(got.point)
        jitter2.append(got.jitter_rms**2 / got.n_frames)
        pat0, dig0 = kept[0]
        holds.append((pat0, dig0))
        R_patient_dig = pat0.T_cam_marker[:3, :3].T @ dig0.T_cam_marker[:3, :3]
    reg = Registration.fit(np.stack([plan.fiducials[n] for n in names]), np.stack(measured), names)
    entry = world.implant.entry
    true_entry_patient = se3.apply(se3.invert(world.T_ct_patient), entry)
    target_error = float(np.linalg.norm(se3.apply(reg.T_ct_patient, true_entry_patient) - entry))
    R_common = reg.T_ct_patient[:3, :3] @ R_patient_dig  # the pen's hold, digitizer → ct
    common = R_common @ dig_cov @ R_common.T
    bias_common, bias_fle2 = _centroid_bias_terms(
        holds, reg.T_ct_patient, entry, {**world.markers, **(markers or {})}, tracker,
        dig_pivot.tip_offset, cfg.centroid_bias_spec,
    )  # fmt: skip
    common = common + bias_common
    ct_fle = 0.0
    if world.stent is not None:
        common = common + world.stent.reseat_covariance(entry)
        ct_fle = world.stent.fle_rms
    dig_fle2 = 3.0 * cfg.seating_spec**2 + float(np.mean(jitter2)) + bias_fle2
    return Calibration(
        T_tool_tip=T_tool_tip,
        T_ct_patient=reg.T_ct_patient,
        tool_pivot=tool_pivot,
        digitizer_pivot=dig_pivot,
        registration=reg,
        tip_error=float(np.linalg.norm(tool_pivot.tip_offset - world.T_tool_tip[:3, 3])),
        axis_error=se3.angle_between(z_design, z_true),
        target_error=target_error,
        frames=frames,
        tool_tip_cov=tool_cov,
        fiducial_fle=math.sqrt(dig_fle2 + ct_fle**2),
        fiducial_common_ct=common,
        ct_fle=ct_fle,
        stent=None if world.stent is None else world.stent.to_dict(),
        markers=markers,
        characterisation=chars,
        led_tolerance=led_tolerance,
    )


__all__ = ["Calibration", "CalibrationConfig", "calibrate"]
