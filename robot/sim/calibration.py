"""The calibration procedure of the simulated robot, before any drilling motion.

1. **Hand-eye data** (:func:`handeye_configurations`, :func:`collect_hand_eye`): a scripted set
   of arm configurations around the ready pose — the tool marker turned by ``angle`` about
   axes spread over the sphere (a golden-spiral sequence, alternating sign) and shifted by up
   to ``offset`` — reached by inverse kinematics; at each, the arm settles and the camera
   takes ``frames`` frames; the tracked tool-marker poses are averaged and paired with the
   flange pose from the kinematics at the measured joints.  Poses where the marker is not seen
   in most frames are dropped.  The result feeds :func:`robot.handeye.calibrate_hand_eye`.
2. **Registration with the robot-held tip** (:func:`register_with_robot`): the drill tip is
   seated on each fiducial (PLM1..n of the plan) — the arm follows the moving jaw, with a
   small random seating error — and each frame's tip position from the kinematics is
   expressed in the patient-marker frame through the *tracked* chain::

       p_patient = T_cam_patient(t)⁻¹ · T_base_cam⁻¹ · p_base,tip(q)          (paper eq. 2)

   with the filtered patient pose and the online camera estimate of
   :class:`~robot.tracked_axis.TrackedAxis` — the robot is the digitizer (its tip is known
   exactly on the flange), and the registration shares the drilling chain's calibration, so
   their systematic errors partly cancel.  The points' window means are registered to the CT
   fiducials (:class:`navigation.calibration.registration.Registration`: SVD, FRE).

The arm is moved by teleporting the simulation's joints (calibration is not the drilling loop
under test); time runs on, so the jaw keeps moving.  Units: m, rad, s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from navigation.calibration.registration import Registration
from planning.errors import CalibrationError
from planning.se3 import Array, as_array, from_rotvec, invert, make_transform, mean_transform
from robot.model import RobotModel
from robot.pose_feed import USABLE, TrackedFrame, usable
from robot.reach import solve_ik
from robot.sim.scene import RobotScene
from robot.tracked_axis import TrackedAxis

GOLDEN = math.pi * (3.0 - math.sqrt(5.0))


def _spiral(n: int, k: int) -> Array:
    z = 1.0 - 2.0 * (k + 0.5) / n
    r = math.sqrt(max(0.0, 1.0 - z * z))
    return np.array([r * math.cos(GOLDEN * k), r * math.sin(GOLDEN * k), z])


def handeye_configurations(
    model: RobotModel,
    q_center: Array,
    n: int = 12,
    angle: float = math.radians(18.0),
    offset: float = 0.03,
) -> list[Array]:
    """``n`` scripted configurations [rad] (module docstring), deterministic."""
    T0 = model.forward(q_center, "tool")
    out = []
    for k in range(n):
        axis = _spiral(n, k)
        shift = offset * _spiral(n, (k * 5 + 3) % n)
        sign = 1.0 if k % 2 == 0 else -1.0
        T = T0 @ from_rotvec(sign * angle * axis, shift)
        out.append(solve_ik(model, "tool", T, q_center).q)
    return out


class HandEyeData(NamedTuple):
    """Paired poses (N, 4, 4) [m], the configurations [rad] they came from, and every frame
    captured (in time order, for the tracking filters)."""

    T_base_flange: Array
    T_cam_tool: Array
    configurations: list[Array]
    frames: list[TrackedFrame]


def _steps(scene: RobotScene, seconds: float) -> int:
    return max(1, round(seconds / scene.world.dt))


def collect_hand_eye(
    scene: RobotScene,
    model: RobotModel,
    configurations: Sequence[Array],
    frames: int = 8,
    settle: float = 0.03,
) -> HandEyeData:
    """Visit each configuration, let the arm settle ``settle`` [s], take ``frames`` frames at
    the camera rate (module docstring)."""
    world, feed = scene.world, scene.feed
    per_frame = _steps(scene, feed.period)
    A, B, used, captured = [], [], [], []
    for q in configurations:
        world.reset_joints(q)
        world.step(_steps(scene, settle))
        Ts, qs = [], []
        for _ in range(frames):
            world.step(per_frame)
            js = world.joint_state()
            fr = feed.capture(world.t, js.q)
            captured.append(fr)
            tool = fr.poses["tool"]
            if usable(tool):
                Ts.append(tool.T_cam_marker)
                qs.append(js.q)
        if len(Ts) < max(1, frames // 2 + 1):
            continue
        B.append(mean_transform(Ts))
        A.append(model.forward(np.mean(qs, axis=0), "flange"))
        used.append(np.asarray(q, float))
    return HandEyeData(np.array(A).reshape(-1, 4, 4), np.array(B).reshape(-1, 4, 4), used, captured)


class RobotRegistration(NamedTuple):
    """The registration and its inputs: digitized points (n, 3) [m, patient frame], their
    per-point jitter RMS [m] and the number of frames used per point."""

    registration: Registration
    points_patient: Array
    jitter_rms: Array
    frames: int

    @property
    def T_ct_patient(self) -> Array:
        return self.registration.T_ct_patient


def register_with_robot(
    scene: RobotScene,
    model: RobotModel,
    tracked: TrackedAxis,
    points_ct: Array,
    names: Sequence[str] | None = None,
    *,
    frames: int = 30,
    settle_frames: int = 4,
    seating_error: float = 0.03e-3,
    rng: np.random.Generator | None = None,
    tip_axis: Array = (0.0, 0.0, -1.0),
    T_tool_tip: Array | None = None,
) -> RobotRegistration:
    """Digitize the fiducials ``points_ct`` (n, 3) [m] with the robot-held tip and register
    (module docstring).  ``seating_error`` [m]: σ per axis of the tip's seating on a divot.

    ``T_tool_tip``: the calibrated drill tip in the tool-marker frame
    (:mod:`robot.sim.tip_calibration`).  With it the drill is an optical digitizer (paper
    eq. 2 with the tracked tool pose: ``p_patient = T_cam_patient⁻¹ · T_cam_tool · p_tool,tip``,
    no kinematics), and the TRUE tip seats in the bead (the bead's divot guides it: the arm's
    IK target is corrected by the PyBullet tip's offset — physics, not the estimate).
    Raises :class:`CalibrationError` when the patient or tool marker is not tracked."""
    pts = as_array(points_ct, (None, 3), "points_ct")
    rng = rng or np.random.default_rng(0)
    world, feed = scene.world, scene.feed
    per_frame = _steps(scene, feed.period)
    axis = np.asarray(tip_axis, float) / np.linalg.norm(tip_axis)
    q = world.joint_state().q
    out, jitter = [], []
    for i, p_ct in enumerate(pts):
        seat = rng.normal(0.0, seating_error, 3)
        samples = []
        for k in range(settle_frames + frames):
            world.step(per_frame)
            target = make_transform(None, (scene.T_base_ct() @ np.append(p_ct, 1.0))[:3])
            target[:3, 3] = target[:3, 3] + seat
            target[:3, :3] = _frame_from_axis(axis)
            q = solve_ik(model, "tip", target, q, axis_only=True, iterations=30).q
            world.reset_joints(q)
            if T_tool_tip is not None:  # the divot guides the TRUE tip in
                off = world.link_pose("tip")[:3, 3] - target[:3, 3]
                corrected = target.copy()
                corrected[:3, 3] -= off
                q = solve_ik(model, "tip", corrected, q, axis_only=True, iterations=30).q
                world.reset_joints(q)
            js = world.joint_state()
            fr = feed.capture(world.t, js.q)
            tracked.process(fr)
            if k < settle_frames:
                continue
            T_cp = tracked.T_cam_patient(world.t)
            pat = fr.poses["patient"]
            tool = fr.poses["tool"]
            if T_cp is None or pat.status not in USABLE or tool.status not in USABLE:
                continue
            if T_tool_tip is not None:
                p = invert(T_cp) @ tool.T_cam_marker @ T_tool_tip[:, 3]
            else:
                p_base = model.forward(js.q, "tip")[:3, 3]
                p = invert(T_cp) @ invert(tracked.T_base_cam) @ np.append(p_base, 1.0)
            samples.append(p[:3])
        if len(samples) < max(3, frames // 2):
            raise CalibrationError(
                field=f"fiducial {i + 1} digitization",
                value=f"{len(samples)} of {frames} frames with both markers tracked",
                expected=f"≥ {max(3, frames // 2)} frames (markers in view)",
            )
        s = np.array(samples)
        m = s.mean(axis=0)
        out.append(m)
        jitter.append(float(np.sqrt(np.mean(np.sum((s - m) ** 2, axis=1)))))
    reg = Registration.fit(pts, np.array(out), names)
    return RobotRegistration(reg, np.array(out), np.array(jitter), frames)


def _frame_from_axis(z: Array) -> Array:
    from planning.se3 import frame_from_z

    return frame_from_z(z)[:3, :3]


__all__ = [
    "HandEyeData",
    "RobotRegistration",
    "collect_hand_eye",
    "handeye_configurations",
    "register_with_robot",
]
