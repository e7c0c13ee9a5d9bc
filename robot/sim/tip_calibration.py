"""The drill tip of the simulated robot, calibrated before any drilling, and its verification.

The URDF's ``tip`` is the drill as designed; the drill in the chuck is off it along its axis
(bur length, chuck insertion: :func:`robot.sim.arm_errors.perturbed_arm`).  So before the
registration the trial calibrates the tip and checks it, as a surgeon would:

1. **pivot** (:func:`pivot_tip`, paper eq. 3): the bur's tip in a pivot divot, the handpiece
   turned about it — ``PIVOT_POSES`` poses tilted ``PIVOT_TILT`` across the drill, each held
   ``PIVOT_FRAMES`` frames whose tracked poses are averaged — into
   :func:`navigation.calibration.pivot.calibrate_pivot`.  Its tip is reported (``pivot_gap``)
   but not used: with the markers as manufactured the tool marker's pose bias changes with
   its orientation, so a pivot over ±35° leaves the tip 0.1–0.5 mm off at the working pose;
2. **calibration divot** (:func:`on_divot`): the tip in a divot on the stent near the site
   (``CALIBRATION_DIVOT_IN_CT``; its place in the patient-marker frame from the stent's
   design, the printed divot off it by the error model's ``divot_position_error_mm``) at the working orientation
   (tilted ``DIVOT_TILT``), ``DIVOT_FRAMES`` frames: ``p_tool,tip = mean(T_patient_tool⁻¹ ·
   p_patient,divot)``.  Both markers are seen as they will be while drilling, so their
   pose-dependent biases largely cancel in the relative chain.  The drill axis stays the
   design's.  The tip on the flange is ``T_flange_tool`` (hand-eye) · ``T_tool_tip``, put in
   the controller's model (:meth:`robot.model.RobotModel.set_tip`);
3. **verification** on a second divot (``VERIFY_DIVOT_IN_CT``): the calibrated tip's mean
   offset along the drill is the bur-length error left; beyond ``VERIFY_LIMIT`` (0.3 mm,
   issue 13) the trial refuses to start (:class:`~planning.errors.CalibrationError`, a clear
   message).

Simplifications (named): a divot holds the tip exactly (the registration's beads carry the
seating error); how the arm is hand-guided into the divots and through the pivot is not
simulated — the tool marker is rendered at the poses the constraint allows, from the PyBullet
truth of the tool → tip offset (physics, never handed to the estimate).  Units: m, rad.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from navigation.calibration.pivot import calibrate_pivot
from navigation.calibration.pivot_quality import PivotResult
from planning.errors import CalibrationError
from planning.se3 import Array, from_rotvec, invert, make_transform, mean_transform
from robot.model import RobotModel
from robot.pose_feed import USABLE, usable
from robot.sim.scene import RobotScene

#: Pivot: poses, camera frames averaged per pose, the tilt range [rad] about axes across the
#: drill (a steady hand-guided pivot: each pose held for ``PIVOT_FRAMES`` frames).
PIVOT_POSES = 60
PIVOT_FRAMES = 12
PIVOT_TILT = (math.radians(15.0), math.radians(35.0))
#: Divots: frames on each, the handpiece's tilt [rad] on it (turned every 4 frames) and the
#: largest bur-length error the verification accepts [m] (issue 13).
DIVOT_FRAMES = 120
DIVOT_TILT = math.radians(10.0)
VERIFY_LIMIT = 0.3e-3
#: The two divots on the stent, in ct [m] from the planned entry, 2 mm below the crest on the
#: buccal flange: the calibration divot 6 mm buccal, the verification divot 6 mm buccal and
#: 5 mm along the arch (their places in the patient frame come from the stent's design).
CALIBRATION_DIVOT_IN_CT = (6e-3, 0.0, -2e-3)
VERIFY_DIVOT_IN_CT = (6e-3, 5e-3, -2e-3)
#: Default per-axis σ [m] of a divot printed off its design (the error model's
#: ``divot_position_error_mm``, its source there).
DIVOT_POSITION_ERROR = 0.05e-3


class TipCalibration(NamedTuple):
    """The calibrated drill: the tip in the tool-marker frame and on the flange (4×4, m), the
    pivot's result, the verification — the calibrated tip's offset from the second divot along
    the drill [m] and across it [m], and the URDF (design) tip's along the drill [m] — and the
    distance [m] between the pivot's tip and the divot-calibrated one."""

    T_tool_tip: Array
    T_flange_tip: Array
    pivot: PivotResult
    verify_axial: float
    verify_lateral: float
    design_axial: float
    pivot_gap: float

    def summary(self) -> dict[str, float]:
        """The figures in mm."""
        return {
            "pivot_rms_mm": self.pivot.rms * 1e3,
            "verify_axial_mm": self.verify_axial * 1e3,
            "verify_lateral_mm": self.verify_lateral * 1e3,
            "design_axial_mm": self.design_axial * 1e3,
            "pivot_gap_mm": self.pivot_gap * 1e3,
        }


def _track(scene: RobotScene, T_base: dict[str, Array], t: float) -> dict:
    """One frame of the roles at the TRUE poses ``T_base`` (role → ``T_base_<role>``)."""
    T_cam_base = invert(scene.T_base_cam)
    frame = scene.scene.render({r: T_cam_base @ T for r, T in T_base.items()}, t)
    markers = scene.tracker.process(frame).markers
    return {r: markers[scene.roles[r]] for r in T_base}


def pivot_tip(scene: RobotScene, model: RobotModel, rng: np.random.Generator) -> PivotResult:
    """Step 1 (module docstring): the tip in the tool-marker frame by pivoting.

    Raises:
        CalibrationError: the tool marker was tracked in fewer than half the poses.
    """
    w = scene.world
    T_tip0, T_tool0 = w.link_pose("tip"), w.link_pose("tool")
    T_tip_tool = invert(T_tip0) @ T_tool0  # physics of the drill in the chuck (truth)
    poses, t = [], w.t
    period = scene.feed.period
    scene.tracker.reset()
    for k in range(PIVOT_POSES):
        phi = 2.0 * math.pi * k / PIVOT_POSES + rng.uniform(-0.2, 0.2)
        tilt = rng.uniform(*PIVOT_TILT)
        R = from_rotvec(tilt * np.array([math.cos(phi), math.sin(phi), 0.0]))
        seen = []
        for _ in range(PIVOT_FRAMES):
            t += period
            tool = _track(scene, {"tool": T_tip0 @ R @ T_tip_tool}, t)["tool"]
            if usable(tool):
                seen.append(tool.T_cam_marker)
        if len(seen) > PIVOT_FRAMES // 2:
            poses.append(mean_transform(seen))  # nearby poses
    scene.tracker.reset()
    if len(poses) < PIVOT_POSES // 2:
        raise CalibrationError(
            field="drill pivot", value=f"{len(poses)} of {PIVOT_POSES} poses tracked",
            expected=f"≥ {PIVOT_POSES // 2} (the tool marker in view)",
        )  # fmt: skip
    return calibrate_pivot(np.array(poses))


def design_tool_tip(model: RobotModel) -> Array:
    """``T_tool_tip`` of the URDF (the drill as designed), from the nominal model."""
    q = model.neutral()
    return invert(model.forward(q, "tool")) @ model.forward(q, "tip")


def on_divot(scene: RobotScene, p_ct_divot: Array, frames: int = DIVOT_FRAMES) -> list[Array]:
    """``T_patient_tool`` of each tracked frame with the TRUE tip in the divot at
    ``p_ct_divot`` (the handpiece at its working orientation, tilted ``DIVOT_TILT`` a
    different way every 4 frames, so that pose-dependent tracking biases average out).

    Raises:
        CalibrationError: fewer than half the frames with both markers tracked.
    """
    w = scene.world
    T_base_tip = w.link_pose("tip")
    T_tip_tool = invert(T_base_tip) @ w.link_pose("tool")  # the drill in the chuck (physics)
    T_base_tip = T_base_tip.copy()
    T_base_tip[:3, 3] = (scene.T_base_ct() @ np.append(p_ct_divot, 1.0))[:3]
    out, t = [], w.t
    scene.tracker.reset()
    for k in range(frames):
        t += scene.feed.period
        phi = 2.0 * math.pi * (k // 4) / max(frames // 4, 1)
        R = from_rotvec(DIVOT_TILT * np.array([math.cos(phi), math.sin(phi), 0.0]))
        poses = _track(
            scene, {"tool": T_base_tip @ R @ T_tip_tool, "patient": w.jaw_pose("patient")}, t
        )
        tool, pat = poses["tool"], poses["patient"]
        if tool.status in USABLE and pat.status in USABLE:
            out.append(invert(pat.T_cam_marker) @ tool.T_cam_marker)
    scene.tracker.reset()
    if len(out) < frames // 2:
        raise CalibrationError(
            field="drill on the divot", value=f"{len(out)} of {frames} frames tracked",
            expected=f"≥ {frames // 2} (both markers in view)",
        )  # fmt: skip
    return out


def divot_in_patient(scene: RobotScene, p_ct_divot: Array) -> Array:
    """The divot's DESIGN position in the patient-marker frame [m] (what the stent's design
    tells the system; the physical divot is off it by the stent's tolerance)."""
    return (invert(scene.T_ct_patient) @ np.append(p_ct_divot, 1.0))[:3]


def axial_lateral(T_pat_tool: list[Array], T_tool_tip: Array, p_pat: Array) -> tuple[float, float]:
    """The mean offset of the tip ``T_tool_tip`` from ``p_pat`` along the drill and across [m]."""
    r = np.mean([(T @ T_tool_tip)[:3, 3] for T in T_pat_tool], axis=0) - p_pat
    axis = (T_pat_tool[0] @ T_tool_tip)[:3, 2]
    return float(r @ axis), float(np.linalg.norm(r - (r @ axis) * axis))


def calibrate_tip(
    scene: RobotScene,
    model: RobotModel,
    T_flange_tool: Array,
    p_ct_entry: Array,
    rng: np.random.Generator,
    limit: float = VERIFY_LIMIT,
    divot_error: float = DIVOT_POSITION_ERROR,
) -> TipCalibration:
    """Pivot, calibrate on the first divot, verify on the second, then put the calibrated
    tip in ``model`` (module docstring).  ``T_flange_tool``: the hand-eye result;
    ``p_ct_entry``: the planned entry (the divots are placed from it); ``divot_error`` [m]:
    per-axis σ of each printed divot off its design.

    Raises:
        CalibrationError: the pivot or a divot lacks frames, or the verified bur length is
            off by more than ``limit`` [m] (the trial must not start).
    """
    pivot = pivot_tip(scene, model, rng)
    T_design = design_tool_tip(model)
    entry = np.asarray(p_ct_entry, float)
    divots = []
    for offset in (CALIBRATION_DIVOT_IN_CT, VERIFY_DIVOT_IN_CT):
        design = entry + np.asarray(offset)
        built = design + rng.normal(0.0, divot_error, 3)  # the stent as printed
        divots.append((on_divot(scene, built), divot_in_patient(scene, design)))
    (cal, p_cal), (ver, p_ver) = divots
    p_tool = np.mean([(invert(T) @ np.append(p_cal, 1.0))[:3] for T in cal], axis=0)
    T_tool_tip = make_transform(T_design[:3, :3], p_tool)
    axial, lateral = axial_lateral(ver, T_tool_tip, p_ver)
    design_axial = axial_lateral(ver, T_design, p_ver)[0]
    if abs(axial) > limit:
        raise CalibrationError(
            f"drill verification on the divot: the calibrated tip is {axial * 1e3:+.2f} mm off "
            f"along the bur (limit ±{limit * 1e3:.2f} mm; the design tip is "
            f"{design_axial * 1e3:+.2f} mm off): the bur length or its seating in the chuck "
            "differs from the calibration — recalibrate the drill before drilling"
        )
    T_flange_tip = np.asarray(T_flange_tool, float) @ T_tool_tip
    model.set_tip(T_flange_tip)
    pivot_gap = float(np.linalg.norm(pivot.tip_offset - p_tool))
    return TipCalibration(T_tool_tip, T_flange_tip, pivot, axial, lateral, design_axial, pivot_gap)


__all__ = [
    "CALIBRATION_DIVOT_IN_CT",
    "DIVOT_FRAMES",
    "DIVOT_POSITION_ERROR",
    "DIVOT_TILT",
    "PIVOT_FRAMES",
    "PIVOT_POSES",
    "PIVOT_TILT",
    "VERIFY_DIVOT_IN_CT",
    "VERIFY_LIMIT",
    "TipCalibration",
    "axial_lateral",
    "calibrate_tip",
    "design_tool_tip",
    "divot_in_patient",
    "on_divot",
    "pivot_tip",
]
