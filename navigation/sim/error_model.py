"""The simulator's error model: every source of error is a named parameter with its source.

Nothing in the simulated worlds is quietly exact.  :class:`ErrorModel` gathers what the
freehand world applies, each with a default and where it comes from (:data:`SOURCES`);
:meth:`ErrorModel.ideal` turns every source off, :meth:`ErrorModel.realistic` is the
default, and :meth:`ErrorModel.load` reads a JSON file of overrides (``--errors FILE.json``,
file units: mm, degrees, px, ms, Hz).  Sources that are not modelled yet are listed in
:data:`NOT_MODELLED` and echoed with every result, so a figure never hides them.

How each source enters (all seeded from the world's seed):

* ``centroid_noise_px`` — each LED's spot centre moves by this σ in each image (the
  simulated camera, :mod:`navigation.sim.camera`);
* ``led_position_error_mm`` — each marker as manufactured: every LED off its design
  position by this per-axis σ, drawn once per world; the tracker knows only the design.
  The countermeasure, on by default (``CalibrationConfig.characterise_markers``,
  :mod:`navigation.sim.characterisation`): before the pivots each marker is shown to the
  camera in several orientations and its as-built geometry characterised from the
  tracker's own points (:func:`navigation.markers.characterise.characterise`), which the
  tracker uses from then on;
* ``stereo_calibration`` — ``"calibrated"``: the tracker's rig is the project's own stereo
  calibration (:func:`navigation.vision.stereo_calib.calibrate_stereo`) of
  ``calibration_pairs`` simulated chessboard pairs of the true rig, the board printed
  ``board_scale_error`` off its nominal square; ``"exact"``: the renderer's rig;
* ``camera_fps``, ``latency_ms`` and ``latency_jitter_ms`` — the camera's rate, the
  capture → display delay and its per-frame jitter (uniform, ±);
* ``camera_clock_offset_ms`` — robot mode: the camera's clock against the robot's, unknown
  to the controller: a frame exposed at robot time ``t`` is stamped ``t + offset`` and paired
  with the joints the robot logged at the stamp (:class:`robot.sim.camera.SimulatedPoseFeed`);
* ``digitization_error_mm`` — per-axis σ of seating the digitizer on a fiducial;
* ``tool_axis_error_deg`` — the drill axis as designed against the true one;
* ``ct_localisation`` — ``"segmented"``: the plan's fiducial coordinates are the beads
  localised (:func:`planning.fiducials.localise_beads`) in a simulated CBCT of the stent
  (:func:`planning.phantom_scan.scan_beads`) at ``ct_voxel_mm``, with a point-spread function
  of σ ``ct_psf_mm``, ``ct_noise_hu`` of noise and streaks of ± ``ct_streak_hu`` next to each
  bead, drawn per world (both modes); ``"exact"``: the true bead centres;
* ``stent_reseat_mm`` and ``stent_reseat_deg`` — the stent sits differently at surgery than
  at the scan: a rigid offset of the stent against the jaw (3-D RMS translation, RMS
  rotation about the bead centroid), drawn per world, so the true patient-to-CT transform
  differs from the one its fiducials imply.

Robot mode only (:mod:`robot.sim.arm_errors`, drawn once per trial from its seed; the
controller's Pinocchio model stays nominal):

* ``joint_offset_deg`` — per-axis σ of each joint's zero offset in the simulated arm;
* ``link_length_error_mm`` — per-component σ of every joint origin's translation (the link
  lengths and offsets of the kinematic chain);
* ``bur_length_error_mm`` — the bur length and chuck insertion of the drill in use: the true
  flange → tip offset is off the URDF's along the drill axis by a uniform draw in ± this;
* ``divot_position_error_mm`` — per-axis σ of each drill-calibration divot on the stent off its
  design (:mod:`robot.sim.tip_calibration`);
* ``joint_compliance_rad_per_nm``, ``drill_thrust_n``, ``crest_lateral_force_n`` — the arm's
  joint compliance and the drilling load that deflects it (:mod:`robot.sim.drilling_load`:
  thrust along the drill while cutting, a lateral force across it on the sloped crest);
* ``bone_wall_stiffness_n_per_mm2``, ``bur_bending_stiffness_n_per_mm``,
  ``side_cutting_force_n_per_mm``, ``hole_clearance_mm`` — the hole's wall
  (:class:`robot.sim.drilling_load.HoleWall`: the bur displaced sideways in its hole is pushed
  back, elastic up to the side-cutting force, above which the wall is cut).  Physics, not
  errors: the ideal model keeps them.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

from planning.errors import FileAccessError, FileFormatError, InputError

#: Where each default comes from.
SOURCES: dict[str, str] = {
    "centroid_noise_px": "assumed sub-pixel centroid jitter of an IR blob tracker (LED flicker, "
    "shimmer, vibration): 0.1 px, the project's stated default in both worlds",
    "led_position_error_mm": "issue 13: LEDs about 0.05 mm off the design (machined marker "
    "body, LED die placement in its package)",
    "stereo_calibration": "the project's own stereo calibration on simulated chessboard pairs "
    "(a real system is never given its rig)",
    "calibration_pairs": "a typical calibration session (OpenCV's sample set has 13 pairs)",
    "board_scale_error": "assumed 0.1 % print-scale tolerance of a laser-printed chessboard",
    "camera_fps": "Point Grey Bumblebee2 BB2-BW-60 datasheet, 640x480 at 48 FPS (paper III.B)",
    "latency_ms": "assumed capture → display delay of a 1394 camera and one processing frame",
    "latency_jitter_ms": "assumed OS scheduling and bus jitter",
    "camera_clock_offset_ms": "assumed residual offset of an unsynchronised camera's "
    "timestamps against the robot controller's clock (no PTP / hardware trigger: host-side "
    "stamping after USB / Ethernet transfer and driver buffering, a nominal latency "
    "subtracted): a few ms, 3 ms taken",
    "digitization_error_mm": "assumed seating repeatability of a digitizer tip in a stent "
    "bead divot (the project's default)",
    "tool_axis_error_deg": "assumed angle between the handpiece's designed and true drill "
    "axis (bur run-out, chuck)",
    "joint_offset_deg": "assumed residual of a factory kinematic calibration: 0.01–0.02° per "
    "joint (the order of the residual after a laser-tracker calibration of an industrial arm, "
    "e.g. Nubiola & Bonev 2013, ABB IRB 1600), 0.015° taken",
    "link_length_error_mm": "assumed residual link-length error of a factory-calibrated arm: "
    "0.05–0.1 mm per component, 0.075 mm taken",
    "bur_length_error_mm": "issue 13: bur length and chuck insertion vary per drill by ±0.5 mm "
    "(uniform)",
    "joint_compliance_rad_per_nm": "assumed joint stiffness of a light-weight arm's "
    "harmonic-drive joints, ~2e4 N·m/rad (order of magnitude; not a datasheet value)",
    "drill_thrust_n": "assumed axial load of osteotomy drilling: surgeons apply ~12–24 N "
    "(1.2–2.4 kg, Brisman 1996, Int J Oral Maxillofac Implants); 15 N taken",
    "crest_lateral_force_n": "assumed lateral force on the bur entering a sloped crest, 3 N",
    "bone_wall_stiffness_n_per_mm2": "the hole wall's contact stiffness per mm of engaged bur "
    "(N/mm of lateral penetration per mm): of the order of the bone's elastic modulus for a "
    "cylinder pressed into a conforming hole; human mandibular trabecular bone 3.5–125.6 MPa, "
    "mean 56 MPa (Misch, Qu & Bidez 1999, J Oral Maxillofac Surg 57:700) — 56 N/mm² taken",
    "bur_bending_stiffness_n_per_mm": "the bur's lateral stiffness at its tip as a steel "
    "cantilever, 3EI/L³ with E 200 GPa, a Ø 2.0 mm pilot drill and 15 mm free length past the "
    "contra-angle's head: ≈ 140 N/mm (computed; the head's bearing play left out)",
    "side_cutting_force_n_per_mm": "the lateral force per mm of engaged bur above which the "
    "wall is cut (the hole widens): the wall's bearing strength, the bone's compressive "
    "strength × the bur's diameter — mandibular trabecular bone 0.22–10.44 MPa, mean 3.9 MPa "
    "(Misch, Qu & Bidez 1999) × 2.0 mm = 7.8 N/mm (the stronger cortical crest not told apart)",
    "hole_clearance_mm": "assumed radial play of a drilled hole over its bur (run-out of a "
    "contra-angle and bur, ~0.01–0.03 mm), 0.02 mm taken",
    "divot_position_error_mm": "assumed printing tolerance of the stent's drill-calibration "
    "divots against its design (stereolithography, ~0.05 mm per axis)",
    "ct_localisation": "the plan's fiducials are segmented in the CT at its voxel size "
    "(planning.fiducials), as a planning station does; a real system is never given them",
    "ct_voxel_mm": "dental CBCT for implant planning reconstructs at 0.2–0.4 mm voxels "
    "(e.g. i-CAT, Planmeca ProMax 3D, Morita Accuitomo; 0.3 mm a common default)",
    "ct_psf_mm": "assumed CBCT point-spread σ 0.25 mm (MTF 10 % at ~1.4 lp/mm, within the "
    "1–2 lp/mm reported for dental CBCT)",
    "ct_noise_hu": "assumed CBCT image noise σ ~60 HU in acrylic (dental CBCT noise is "
    "several times a multislice CT's; 40–100 HU at clinical doses)",
    "ct_streak_hu": "assumed ±300 HU beam-hardening / scatter streaks next to a radio-opaque "
    "bead (2 per bead, within a bead radius of its centre)",
    "stent_reseat_mm": "issue 13: a stent re-seated on the teeth/mucosa sits ~0.1–0.2 mm "
    "off its scan position; 0.15 mm (3-D RMS) taken",
    "stent_reseat_deg": "issue 13: and ~0.5° (RMS rotation about the beads' centroid)",
}

#: Sources of real error the simulator does not model yet (echoed with every result).
NOT_MODELLED = (
    "ct_geometry (the CT's voxel size and geometry are exact; the bead scan leaves the "
    "anatomy out)",
    "jaw_and_stent_deformation (the jaw, the stent and its beads are rigid under load)",
    "link bending and chatter (robot mode: the compliance is per joint, the load quasi-static)",
)

_KINDS = ("calibrated", "exact")
_CT_KINDS = ("segmented", "exact")


@dataclass(frozen=True)
class ErrorModel:
    """The error sources of a simulated world (module docstring).  File/CLI units."""

    centroid_noise_px: float = 0.1
    led_position_error_mm: float = 0.05
    stereo_calibration: str = "calibrated"
    calibration_pairs: int = 10
    board_scale_error: float = 0.001
    camera_fps: float = 48.0
    latency_ms: float = 20.0
    latency_jitter_ms: float = 5.0
    camera_clock_offset_ms: float = 3.0
    digitization_error_mm: float = 0.10
    tool_axis_error_deg: float = 0.25
    joint_offset_deg: float = 0.015
    link_length_error_mm: float = 0.075
    bur_length_error_mm: float = 0.5
    joint_compliance_rad_per_nm: float = 5e-5
    drill_thrust_n: float = 15.0
    crest_lateral_force_n: float = 3.0
    bone_wall_stiffness_n_per_mm2: float = 56.0
    bur_bending_stiffness_n_per_mm: float = 140.0
    side_cutting_force_n_per_mm: float = 7.8
    hole_clearance_mm: float = 0.02
    divot_position_error_mm: float = 0.05
    ct_localisation: str = "segmented"
    ct_voxel_mm: float = 0.3
    ct_psf_mm: float = 0.25
    ct_noise_hu: float = 60.0
    ct_streak_hu: float = 300.0
    stent_reseat_mm: float = 0.15
    stent_reseat_deg: float = 0.5

    def __post_init__(self) -> None:
        bounds = {
            "centroid_noise_px": (0.0, 5.0),
            "led_position_error_mm": (0.0, 1.0),
            "board_scale_error": (0.0, 0.05),
            "camera_fps": (10.0, 500.0),
            "latency_ms": (0.0, 500.0),
            "latency_jitter_ms": (0.0, 100.0),
            "camera_clock_offset_ms": (-50.0, 50.0),
            "digitization_error_mm": (0.0, 5.0),
            "tool_axis_error_deg": (0.0, 10.0),
            "joint_offset_deg": (0.0, 1.0),
            "link_length_error_mm": (0.0, 5.0),
            "bur_length_error_mm": (0.0, 5.0),
            "joint_compliance_rad_per_nm": (0.0, 1e-3),
            "drill_thrust_n": (0.0, 100.0),
            "crest_lateral_force_n": (0.0, 50.0),
            "bone_wall_stiffness_n_per_mm2": (0.0, 1e5),
            "bur_bending_stiffness_n_per_mm": (1.0, 1e5),
            "side_cutting_force_n_per_mm": (0.0, 1e3),
            "hole_clearance_mm": (0.0, 1.0),
            "divot_position_error_mm": (0.0, 1.0),
            "ct_voxel_mm": (0.1, 1.0),
            "ct_psf_mm": (0.0, 2.0),
            "ct_noise_hu": (0.0, 1000.0),
            "ct_streak_hu": (0.0, 5000.0),
            "stent_reseat_mm": (0.0, 2.0),
            "stent_reseat_deg": (0.0, 5.0),
        }
        for name, (lo, hi) in bounds.items():
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not (math.isfinite(v) and lo <= v <= hi)
            ):
                raise InputError(field=f"errors.{name}", value=v, expected=f"{lo:g}–{hi:g}")
        if self.stereo_calibration not in _KINDS:
            raise InputError(
                field="errors.stereo_calibration", value=self.stereo_calibration,
                expected=" or ".join(_KINDS),
            )  # fmt: skip
        if self.ct_localisation not in _CT_KINDS:
            raise InputError(
                field="errors.ct_localisation", value=self.ct_localisation,
                expected=" or ".join(_CT_KINDS),
            )  # fmt: skip
        n = self.calibration_pairs
        if isinstance(n, bool) or not isinstance(n, int) or not 4 <= n <= 50:
            raise InputError(field="errors.calibration_pairs", value=n, expected="an integer 4–50")
        if self.latency_jitter_ms > self.latency_ms:
            raise InputError(
                field="errors.latency_jitter_ms", value=self.latency_jitter_ms,
                expected=f"≤ latency_ms ({self.latency_ms:g})",
            )  # fmt: skip

    @classmethod
    def realistic(cls) -> ErrorModel:
        """Every source at its default."""
        return cls()

    @classmethod
    def ideal(cls) -> ErrorModel:
        """Every source off: no centroid noise, exact markers and rig, no jitter, exact
        seating and drill axis, the CT's exact bead centres and a stent that reseats exactly
        (the camera rate and latency stay: they are not errors).  The renderer's pixels stay
        too: its spot centroids' bias (pixel-locking, ≈ 0.008 px per axis,
        :mod:`navigation.sim.centroid_bias`), the same every frame while a marker holds
        still, which the display's uncertainty carries as
        :data:`~navigation.guidance.navigator.CENTROID_BIAS_PX`."""
        return cls(
            centroid_noise_px=0.0, led_position_error_mm=0.0, stereo_calibration="exact",
            board_scale_error=0.0, latency_jitter_ms=0.0, camera_clock_offset_ms=0.0,
            digitization_error_mm=0.0,
            tool_axis_error_deg=0.0, joint_offset_deg=0.0, link_length_error_mm=0.0,
            bur_length_error_mm=0.0, joint_compliance_rad_per_nm=0.0, drill_thrust_n=0.0,
            crest_lateral_force_n=0.0, divot_position_error_mm=0.0, ct_localisation="exact",
            stent_reseat_mm=0.0, stent_reseat_deg=0.0,
        )  # fmt: skip

    def without(self, source: str) -> ErrorModel:
        """This model with ``source`` switched off (its ideal value) — one row of the
        error budget's ablation."""
        table = {**ABLATABLE, **ROBOT_ABLATABLE}
        if source not in table:
            raise InputError(field="source", value=source, expected=" / ".join(table))
        ideal = ErrorModel.ideal()
        keys = table[source]
        return replace(self, **{k: getattr(ideal, k) for k in keys})

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ErrorModel:
        """A realistic model with the overrides of a JSON object file (file units)."""
        p = Path(path)
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise FileAccessError(
                field="--errors", value=str(p), expected="an existing JSON file"
            ) from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise FileFormatError(
                field="--errors", value=str(p), expected=f"a UTF-8 JSON object ({exc})"
            ) from None
        return cls.from_dict(data)

    @classmethod
    def from_dict(cls, data: Any) -> ErrorModel:
        """A realistic model with the overrides in ``data`` (unknown keys are refused)."""
        if not isinstance(data, dict):
            raise FileFormatError(
                field="--errors", value=type(data).__name__, expected="a JSON object"
            )
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names - {"not_modelled", "sources"})
        if unknown:
            raise InputError(field="--errors", value=unknown, expected=" / ".join(sorted(names)))
        return cls(**{k: v for k, v in data.items() if k in names})

    def to_dict(self) -> dict[str, Any]:
        """The model in full, with the sources of its defaults and what is not modelled."""
        out: dict[str, Any] = asdict(self)
        out["sources"] = dict(SOURCES)
        out["not_modelled"] = list(NOT_MODELLED)
        return out


#: The budget's ablation rows: a source name → the parameters it switches off together.
ABLATABLE: dict[str, tuple[str, ...]] = {
    "centroid_noise": ("centroid_noise_px",),
    "led_manufacturing": ("led_position_error_mm",),
    "stereo_calibration": ("stereo_calibration", "board_scale_error"),
    "latency_jitter": ("latency_jitter_ms",),
    "digitization": ("digitization_error_mm",),
    "tool_axis": ("tool_axis_error_deg",),
    "ct_localisation": ("ct_localisation",),
    "stent_reseating": ("stent_reseat_mm", "stent_reseat_deg"),
}

#: The robot's own sources (robot mode only; the freehand budget leaves them out).
ROBOT_ABLATABLE: dict[str, tuple[str, ...]] = {
    "robot_kinematics": ("joint_offset_deg", "link_length_error_mm"),
    "bur_length": ("bur_length_error_mm", "divot_position_error_mm"),
    "compliance": ("joint_compliance_rad_per_nm", "drill_thrust_n", "crest_lateral_force_n"),
    "clock_offset": ("camera_clock_offset_ms",),
}


def resolve(spec: str | os.PathLike[str] | ErrorModel | None) -> ErrorModel:
    """``realistic`` (default), ``ideal``, a JSON file or a model → a model."""
    if isinstance(spec, ErrorModel):
        return spec
    if spec is None or spec == "realistic":
        return ErrorModel.realistic()
    if spec == "ideal":
        return ErrorModel.ideal()
    return ErrorModel.load(spec)


__all__ = ["ABLATABLE", "NOT_MODELLED", "ROBOT_ABLATABLE", "SOURCES", "ErrorModel", "resolve"]
