"""Registration of robot and camera: eye-to-hand calibration of the tool marker on the flange.

The camera is fixed (``T_base_cam``), the tool (handpiece) LED marker rides on the flange
(``T_flange_tool``).  For every robot pose ``i`` the kinematics give ``T_base_flange,i`` and the
tracker gives ``T_cam_tool,i``; both chains reach the same marker::

    T_base_flange,i · T_flange_tool = T_base_cam · T_cam_tool,i          (AX = ZB)

Solved in two steps:

1. a closed-form solution from OpenCV.  ``cv2.calibrateHandEye`` (Tsai, **Park–Martin**,
   **Horaud–Dornaika**, Andreff, Daniilidis) in its eye-to-hand form — the robot poses are
   passed *inverted* (``T_flange_base,i`` as "gripper → base") and the result is
   ``T_base_cam`` — then ``T_flange_tool`` as the chordal mean of
   ``T_flange_base,i · T_base_cam · T_cam_tool,i``; or ``cv2.calibrateRobotWorldHandEye``
   (Shah, Li), which gives both at once;
2. optional refinement (``refine=True``): nonlinear least squares over both transforms on the
   marker's LED positions in ``cam``, the depth residual scaled down by ``depth_ratio`` (a
   stereo camera measures depth ≈ Z/B times worse than the lateral position), started from 1.

Before solving, the data set is checked: at least ``min_poses`` poses, a rotation spread (largest
angle of a flange orientation from their chordal mean) of at least ``min_spread`` and rotations
about at least two axes (the second singular value of the orientations' rotation vectors about
their mean ≥ ``min_axis_spread``) — hand-eye calibration is undetermined from translations or
from rotations about one axis (OpenCV's note: "a minimum of 2 motions with non parallel rotation
axes").  Otherwise :class:`~planning.errors.CalibrationError` names the figure.

Residuals (per pose, in the tool-marker frame): ``E_i = (T_base_flange,i X)⁻¹ · Z · T_cam_tool,i``,
its rotation angle [rad] and translation [m]; the result carries their RMS and max.
Units: m, rad.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from planning import se3
from planning.errors import CalibrationError, InputError, ShapeError
from planning.se3 import Array

#: ``method`` name → (OpenCV function family, flag).
METHODS: dict[str, tuple[str, int]] = {
    "park": ("hand_eye", cv2.CALIB_HAND_EYE_PARK),
    "horaud": ("hand_eye", cv2.CALIB_HAND_EYE_HORAUD),
    "tsai": ("hand_eye", cv2.CALIB_HAND_EYE_TSAI),
    "andreff": ("hand_eye", cv2.CALIB_HAND_EYE_ANDREFF),
    "daniilidis": ("hand_eye", cv2.CALIB_HAND_EYE_DANIILIDIS),
    "shah": ("robot_world", cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH),
    "li": ("robot_world", cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI),
}

#: Default smallest accepted rotation spread [rad].
DEFAULT_MIN_SPREAD = math.radians(10.0)
#: Default smallest accepted spread about the second rotation axis [rad].
DEFAULT_MIN_AXIS_SPREAD = math.radians(3.0)
#: Points of a 40 mm tetrahedron [m] standing in for the marker when no LEDs are given.
_DEFAULT_POINTS = np.array([[0.02, 0.0, 0.0], [-0.02, 0.0, 0.0], [0.0, 0.02, 0.0], [0.0, 0, 0.02]])


class HandEyeResult(NamedTuple):
    """Outcome of :func:`calibrate_hand_eye`.

    T_base_cam: camera (``cam``) pose in the robot base [m].
    T_flange_tool: tool-marker pose on the flange [m].
    rotation_rms / rotation_max [rad], translation_rms / translation_max [m]: residuals of
    ``AX = ZB`` over the poses (see the module docstring); ``residuals_rotation`` and
    ``residuals_translation`` per pose.
    rotation_spread [rad], axis_spread [rad]: the data set's figures (module docstring).
    n_poses: poses used; method: the closed-form method; refined: whether step 2 ran.
    """

    T_base_cam: Array
    T_flange_tool: Array
    rotation_rms: float
    rotation_max: float
    translation_rms: float
    translation_max: float
    residuals_rotation: Array
    residuals_translation: Array
    rotation_spread: float
    axis_spread: float
    n_poses: int
    method: str
    refined: bool

    @property
    def T_tool_flange(self) -> Array:
        return se3.invert(self.T_flange_tool)

    def T_tool_tip(self, T_flange_tip: ArrayLike) -> Array:
        """The tip calibration implied by this result and the tool's ``T_flange_tip`` [m]
        (``T_tool_tip = T_flange_tool⁻¹ · T_flange_tip``; paper eq. 1's ``F_ToolTip``)."""
        return self.T_tool_flange @ se3.validate_transform(T_flange_tip, "T_flange_tip")

    def summary(self) -> dict[str, float | int | str]:
        """Figures in display units (mm, degrees) for reports."""
        return {
            "method": self.method,
            "refined": self.refined,
            "n_poses": self.n_poses,
            "rotation_rms_deg": math.degrees(self.rotation_rms),
            "rotation_max_deg": math.degrees(self.rotation_max),
            "translation_rms_mm": self.translation_rms * 1e3,
            "translation_max_mm": self.translation_max * 1e3,
            "rotation_spread_deg": math.degrees(self.rotation_spread),
            "axis_spread_deg": math.degrees(self.axis_spread),
        }


def _stack(poses: ArrayLike | Sequence[ArrayLike], name: str) -> Array:
    arr = np.asarray(poses, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise ShapeError(field=name, value=f"shape {arr.shape}", expected="(N, 4, 4) poses")
    for k, T in enumerate(arr):
        se3.validate_transform(T, f"{name}[{k}]", tol=1e-5)
    return arr


def rotation_figures(R: Array) -> tuple[float, float]:
    """``(spread, axis_spread)`` [rad] of rotations ``R`` (N, 3, 3): the largest angle from their
    chordal mean, and the second singular value (RMS-normalised) of their rotation vectors
    about the mean — near 0 when all rotations share one axis."""
    mean = se3.orthonormalize(R.sum(axis=0))
    rel = Rotation.from_matrix(np.einsum("ji,njk->nik", mean, R)).as_rotvec()
    spread = float(np.max(np.linalg.norm(rel, axis=1)))
    centred = rel - rel.mean(axis=0)
    sv = np.linalg.svd(centred / math.sqrt(len(R)), compute_uv=False)
    return spread, float(sv[1]) if len(sv) > 1 else 0.0


def check_data(
    T_base_flange: Array,
    T_cam_tool: Array,
    min_poses: int = 10,
    min_spread: float = DEFAULT_MIN_SPREAD,
    min_axis_spread: float = DEFAULT_MIN_AXIS_SPREAD,
) -> tuple[float, float]:
    """Validate a hand-eye data set; returns ``(rotation_spread, axis_spread)`` [rad].

    Raises :class:`ShapeError`/:class:`TransformError` on malformed poses and
    :class:`CalibrationError` on too few poses, too little rotation or rotations about one
    axis (the message gives the figure and the requirement)."""
    if len(T_base_flange) != len(T_cam_tool):
        raise ShapeError(
            field="T_cam_tool",
            value=f"{len(T_cam_tool)} poses",
            expected=f"{len(T_base_flange)} poses, one per robot pose",
        )
    n = len(T_base_flange)
    if n < max(3, min_poses):
        raise CalibrationError(
            field="hand-eye poses", value=n, expected=f"at least {max(3, min_poses)} robot poses"
        )
    spread, axis_spread = rotation_figures(T_base_flange[:, :3, :3])
    if spread < min_spread:
        raise CalibrationError(
            "the flange must turn between the poses; translations alone leave X undetermined",
            field="hand-eye rotation spread",
            value=f"{math.degrees(spread):.2f}°",
            expected=f"≥ {math.degrees(min_spread):.2f}°",
        )
    if axis_spread < min_axis_spread:
        raise CalibrationError(
            "the rotations (nearly) share one axis; turn the flange about a second axis",
            field="hand-eye rotation axis spread",
            value=f"{math.degrees(axis_spread):.2f}°",
            expected=f"≥ {math.degrees(min_axis_spread):.2f}°",
        )
    return spread, axis_spread


def _closed_form(T_base_flange: Array, T_cam_tool: Array, method: str) -> tuple[Array, Array]:
    family, flag = METHODS[method]
    if family == "hand_eye":
        T_flange_base = np.array([se3.invert(T) for T in T_base_flange])
        R_c, t_c = cv2.calibrateHandEye(
            list(T_flange_base[:, :3, :3]),
            list(T_flange_base[:, :3, 3:4]),
            list(T_cam_tool[:, :3, :3]),
            list(T_cam_tool[:, :3, 3:4]),
            method=flag,
        )
        T_base_cam = se3.make_transform(se3.orthonormalize(R_c), np.ravel(t_c))
        X = np.array(
            [se3.invert(Tb) @ T_base_cam @ Tc for Tb, Tc in zip(T_base_flange, T_cam_tool)]
        )
        return T_base_cam, se3.mean_transform(X)
    # robot-world form  A X = Z B  with  A = T_tool_cam,i,  X = T_cam_base ("base → world"),
    # Z = T_tool_flange ("gripper → cam"),  B = T_flange_base,i
    T_tool_cam = np.array([se3.invert(T) for T in T_cam_tool])
    T_flange_base = np.array([se3.invert(T) for T in T_base_flange])
    R_w, t_w, R_g, t_g = cv2.calibrateRobotWorldHandEye(
        list(T_tool_cam[:, :3, :3]),
        list(T_tool_cam[:, :3, 3:4]),
        list(T_flange_base[:, :3, :3]),
        list(T_flange_base[:, :3, 3:4]),
        method=flag,
    )
    T_cam_base = se3.make_transform(se3.orthonormalize(R_w), np.ravel(t_w))
    T_tool_flange = se3.make_transform(se3.orthonormalize(R_g), np.ravel(t_g))
    return se3.invert(T_cam_base), se3.invert(T_tool_flange)


def residuals(
    T_base_flange: Array, T_cam_tool: Array, T_base_cam: Array, T_flange_tool: Array
) -> tuple[Array, Array]:
    """Per-pose rotation [rad] and translation [m] residuals of ``AX = ZB`` (module docstring)."""
    E = np.einsum("nij,jk->nik", T_base_flange, T_flange_tool)
    E = np.array([se3.invert(e) for e in E]) @ (T_base_cam @ T_cam_tool)
    cos = np.clip((np.trace(E[:, :3, :3], axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return np.arccos(cos), np.linalg.norm(E[:, :3, 3], axis=1)


def _refine(
    T_base_flange: Array,
    T_cam_tool: Array,
    T_base_cam: Array,
    T_flange_tool: Array,
    points: Array,
    depth_ratio: float,
) -> tuple[Array, Array]:
    """Least squares on the marker points in ``cam`` (depth residual / ``depth_ratio``)."""
    meas = np.einsum("nij,pj->npi", T_cam_tool[:, :3, :3], points) + T_cam_tool[:, None, :3, 3]
    w = np.array([1.0, 1.0, 1.0 / depth_ratio])

    def unpack(x: Array) -> tuple[Array, Array]:
        Z = se3.from_rotvec(x[0:3], x[3:6]) @ T_base_cam
        X = T_flange_tool @ se3.from_rotvec(x[6:9], x[9:12])
        return Z, X

    def fun(x: Array) -> Array:
        Z, X = unpack(x)
        pred = se3.invert(Z) @ T_base_flange @ X  # predicted T_cam_tool,i
        p = np.einsum("nij,pj->npi", pred[:, :3, :3], points) + pred[:, None, :3, 3]
        return ((p - meas) * w).ravel()

    sol = least_squares(fun, np.zeros(12), method="lm", x_scale=0.01)
    return unpack(sol.x)


def calibrate_hand_eye(
    T_base_flange: ArrayLike,
    T_cam_tool: ArrayLike,
    *,
    method: str = "park",
    refine: bool = True,
    marker_points: ArrayLike | None = None,
    depth_ratio: float = 5.0,
    min_poses: int = 10,
    min_spread: float = DEFAULT_MIN_SPREAD,
    min_axis_spread: float = DEFAULT_MIN_AXIS_SPREAD,
    max_rotation_rms: float = math.radians(1.0),
    max_translation_rms: float = 2e-3,
) -> HandEyeResult:
    """Eye-to-hand calibration from N robot poses ``T_base_flange`` (N, 4, 4) [m] and the tracked
    tool-marker poses ``T_cam_tool`` (N, 4, 4) [m] (see the module docstring).

    ``marker_points`` (P, 3) [m]: the marker's LEDs (for the refinement's residuals).  Raises
    :class:`InputError` on an unknown method, :class:`CalibrationError` on a data set with too
    few poses or too little rotation (before solving) and when the residuals exceed
    ``max_rotation_rms`` [rad] / ``max_translation_rms`` [m] (outliers, a slipped marker).
    """
    if method not in METHODS:
        raise InputError(field="method", value=method, expected=" | ".join(METHODS))
    if not (math.isfinite(depth_ratio) and depth_ratio >= 1.0):
        raise InputError(field="depth_ratio", value=depth_ratio, expected="≥ 1")
    A = _stack(T_base_flange, "T_base_flange")
    B = _stack(T_cam_tool, "T_cam_tool")
    spread, axis_spread = check_data(A, B, min_poses, min_spread, min_axis_spread)
    try:
        Z, X = _closed_form(A, B, method)
    except cv2.error as exc:
        raise CalibrationError(f"OpenCV {method}: {exc}") from None
    if refine:
        pts = (
            _DEFAULT_POINTS
            if marker_points is None
            else se3.as_array(marker_points, (None, 3), "marker_points")
        )
        Z, X = _refine(A, B, Z, X, pts, depth_ratio)
    rot, trans = residuals(A, B, Z, X)
    rot_rms = float(np.sqrt(np.mean(rot**2)))
    trans_rms = float(np.sqrt(np.mean(trans**2)))
    if not (rot_rms <= max_rotation_rms and trans_rms <= max_translation_rms):
        k = int(np.argmax(trans))
        raise CalibrationError(
            f"worst pose {k}: {trans[k] * 1e3:.3f} mm, {math.degrees(rot[k]):.3f}°",
            field="hand-eye residuals",
            value=f"{trans_rms * 1e3:.3f} mm / {math.degrees(rot_rms):.3f}° RMS",
            expected=(
                f"≤ {max_translation_rms * 1e3:.3f} mm / {math.degrees(max_rotation_rms):.3f}°"
            ),
        )
    return HandEyeResult(
        Z, X, rot_rms, float(rot.max()), trans_rms, float(trans.max()), rot, trans,
        spread, axis_spread, len(A), method, bool(refine),
    )  # fmt: skip


__all__ = [
    "METHODS",
    "HandEyeResult",
    "calibrate_hand_eye",
    "check_data",
    "residuals",
    "rotation_figures",
]
