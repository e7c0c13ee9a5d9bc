"""Pinhole camera with lens distortion, and the stereo rig (paper III.B, Fig. 6).

The camera model is OpenCV's: a point ``(X, Y, Z)`` [m] in the camera's optical frame
(x right, y down, z forward) has normalised coordinates ``x = X/Z, y = Y/Z``; the lens
distorts them with the Brown–Conrady model (radial ``k1 k2 k3``, tangential ``p1 p2``),

    r² = x² + y²,  s = 1 + k1 r² + k2 r⁴ + k3 r⁶
    x_d = x s + 2 p1 x y + p2 (r² + 2 x²),  y_d = y s + p1 (r² + 2 y²) + 2 p2 x y

and the intrinsic matrix ``K`` maps them to pixels ``(u, v) = K (x_d, y_d, 1)``.
"Ideal" pixels are ``K (x, y, 1)`` — what a distortion-free camera with the same ``K``
would see.  Pixel centres are at integer coordinates (OpenCV convention).

The rig follows ``cv2.stereoCalibrate``: ``x_right = R @ x_left + T``, so
``T_right_cam = [R | T]`` with ``cam`` = the left camera's optical frame.  For stereo
matching the rig also provides its rectification (``cv2.stereoRectify``): two virtual
pinhole cameras with parallel optical axes in which corresponding points share a row.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import ArrayLike

from planning.errors import GeometryError, InputError, ShapeError
from planning.se3 import Array, as_array, from_rotvec

#: Termination criteria for ``cv2.undistortPoints`` (its default is 5 fixed iterations,
#: which leaves a visible error towards the image corners).
UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)

#: Bumblebee2 BB2-BW-60 (paper III.B): 6.0 mm lens, 7.4 µm pixels, 640×480.
BB2_FOCAL_MM = 6.0
BB2_PIXEL_UM = 7.4
BB2_IMAGE_SIZE = (640, 480)
#: Baseline assumed by DESIGN.md [m].
BB2_BASELINE_M = 0.120


def _frozen_array(arr: np.ndarray) -> np.ndarray:
    arr = np.array(arr, dtype=np.float64, copy=True)
    arr.flags.writeable = False
    return arr


def _as_points(points: ArrayLike, dim: int, name: str) -> Array:
    """``(N, dim)`` finite float64 points; a single ``(dim,)`` point becomes ``(1, dim)``."""
    if isinstance(points, np.ndarray) and points.dtype == np.float64 and points.ndim == 2:
        if points.shape[1] == dim and np.isfinite(points).all():
            return points
    if np.ndim(points) == 1 and np.shape(points)[0] == dim:
        points = np.reshape(points, (1, dim))
    return as_array(points, (None, dim), name)


@dataclass(frozen=True, eq=False)
class PinholeCamera:
    """One camera: intrinsics ``K`` [px], distortion ``dist`` (k1 k2 p1 p2 k3), image size.

    Attributes
    ----------
    K: (3, 3) intrinsic matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` [px].
    dist: (5,) OpenCV distortion coefficients ``k1 k2 p1 p2 k3`` (4 are accepted, k3 = 0).
    image_size: ``(width, height)`` [px].
    """

    K: Array
    dist: Array
    image_size: tuple[int, int]

    def __post_init__(self) -> None:
        K = as_array(self.K, (3, 3), "K")
        if not np.allclose(K[2], [0.0, 0.0, 1.0], atol=1e-9) or abs(K[1, 0]) > 1e-9:
            raise InputError(field="K", value=K, expected="[[fx, s, cx], [0, fy, cy], [0, 0, 1]]")
        if not (K[0, 0] > 0 and K[1, 1] > 0) or abs(np.linalg.det(K)) < 1e-9:
            raise InputError(
                "singular K",
                field="K",
                value=f"fx={K[0, 0]:.6g}, fy={K[1, 1]:.6g}",
                expected="fx > 0 and fy > 0 (a non-singular intrinsic matrix)",
            )
        dist = np.asarray(self.dist, dtype=np.float64).reshape(-1) if np.size(self.dist) else None
        if dist is None or dist.shape not in ((4,), (5,)) or np.ndim(self.dist) > 2:
            raise ShapeError(
                field="dist",
                value=f"shape {np.shape(self.dist)}",
                expected="4 or 5 coefficients k1 k2 p1 p2 [k3]",
            )
        dist = as_array(dist, (dist.size,), "dist")
        if dist.size == 4:
            dist = np.append(dist, 0.0)
        size = self.image_size
        try:
            w, h = (int(v) for v in size)
            ok = len(tuple(size)) == 2 and all(float(v) == int(v) for v in size)
        except (TypeError, ValueError):
            ok = False
        if not ok or w <= 0 or h <= 0:
            raise InputError(
                field="image_size", value=size, expected="(width, height), positive integers [px]"
            )
        if not (0.0 < K[0, 2] < w and 0.0 < K[1, 2] < h):
            raise InputError(
                field="K",
                value=f"principal point ({K[0, 2]:.1f}, {K[1, 2]:.1f})",
                expected=f"inside the {w}×{h} image (K for another resolution?)",
            )
        object.__setattr__(self, "K", _frozen_array(K))
        object.__setattr__(self, "dist", _frozen_array(dist))
        object.__setattr__(self, "image_size", (w, h))

    # --- intrinsics -----------------------------------------------------------------------

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def width(self) -> int:
        return self.image_size[0]

    @property
    def height(self) -> int:
        return self.image_size[1]

    @functools.cached_property
    def undistort_criteria(self) -> tuple[int, int, float]:
        """``cv2.undistortPoints`` criteria: the fewest fixed iterations (5 to 40) that invert
        this lens's distortion to 1e-6 px everywhere on the image border (checked once)."""
        w, h = self.image_size
        t = np.linspace(0.0, 1.0, 33)
        border = np.concatenate(
            [
                np.stack([t * (w - 1), np.zeros_like(t)], 1),
                np.stack([t * (w - 1), np.full_like(t, h - 1)], 1),
                np.stack([np.zeros_like(t), t * (h - 1)], 1),
                np.stack([np.full_like(t, w - 1), t * (h - 1)], 1),
            ]
        )
        for n in (5, 8, 12, 20, 40):
            crit = (cv2.TERM_CRITERIA_COUNT, n, 0.0)
            xy = cv2.undistortPoints(border[:, None, :], self.K, self.dist, criteria=crit)
            back = self.normalized_to_pixels(xy.reshape(-1, 2))
            if np.abs(back - border).max() < 1e-6:
                return crit
        return UNDISTORT_CRITERIA

    @functools.cached_property
    def K_inv(self) -> Array:
        return _frozen_array(np.linalg.inv(self.K))

    # --- projection -----------------------------------------------------------------------

    def distort_normalized(self, xy: ArrayLike) -> Array:
        """Apply the lens distortion to normalised coordinates ``(N, 2)`` → distorted ``(N, 2)``."""
        xy = np.asarray(xy, dtype=np.float64)
        k1, k2, p1, p2, k3 = self.dist
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        s = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * s + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * s + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.stack([xd, yd], axis=1)

    def normalized_to_pixels(self, xy: ArrayLike, distort: bool = True) -> Array:
        """Normalised coordinates → pixels, with or without the lens distortion."""
        xy = np.asarray(xy, dtype=np.float64)
        if distort:
            xy = self.distort_normalized(xy)
        K = self.K
        u = K[0, 0] * xy[:, 0] + K[0, 1] * xy[:, 1] + K[0, 2]
        v = K[1, 1] * xy[:, 1] + K[1, 2]
        return np.stack([u, v], axis=1)

    def project(self, points: ArrayLike, *, allow_behind: bool = False) -> Array:
        """Project ``(N, 3)`` points [m] in this camera's frame to distorted pixels ``(N, 2)``.

        Points with ``Z ≤ 0`` cannot be imaged: they raise :class:`GeometryError`, or,
        with ``allow_behind=True``, give NaN rows (the caller masks them).
        """
        pts = _as_points(points, 3, "points")
        z = pts[:, 2]
        behind = z <= 1e-9
        if np.any(behind) and not allow_behind:
            raise GeometryError(
                field="points",
                value=f"{int(behind.sum())} point(s) with Z ≤ 0 (first Z = {z[behind][0]:.4g} m)",
                expected="points in front of the camera (Z > 0) [m]",
            )
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = pts[:, :2] / np.where(behind, np.nan, z)[:, None]
        return self.normalized_to_pixels(xy)

    def normalize(self, px: ArrayLike) -> Array:
        """Distorted pixels ``(N, 2)`` → undistorted normalised coordinates ``(N, 2)``."""
        px = _as_points(px, 2, "px")
        if px.shape[0] == 0:
            return np.zeros((0, 2))
        out = cv2.undistortPoints(
            px.reshape(-1, 1, 2), self.K, self.dist, criteria=self.undistort_criteria
        )
        return out.reshape(-1, 2).astype(np.float64)

    def undistort_pixels(self, px: ArrayLike) -> Array:
        """Distorted pixels ``(N, 2)`` → ideal (undistorted) pixels ``(N, 2)``, same ``K``."""
        return self.normalized_to_pixels(self.normalize(px), distort=False)

    def rays(self, px: ArrayLike) -> Array:
        """Unit viewing rays ``(N, 3)`` in the camera frame through distorted pixels ``px``."""
        xy = self.normalize(px)
        d = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def in_image(self, px: ArrayLike, margin: float = 0.0) -> np.ndarray:
        """Boolean mask of the pixels ``(N, 2)`` inside the image (NaN → False)."""
        px = np.asarray(px, dtype=np.float64)
        w, h = self.image_size
        with np.errstate(invalid="ignore"):
            return (
                (px[:, 0] >= -0.5 + margin)
                & (px[:, 0] <= w - 0.5 - margin)
                & (px[:, 1] >= -0.5 + margin)
                & (px[:, 1] <= h - 0.5 - margin)
            )


class Rectification(NamedTuple):
    """``cv2.stereoRectify`` of a rig (``CALIB_ZERO_DISPARITY``).

    ``R1``/``R2`` rotate the left/right camera frames into the rectified frames
    (``x_rect1 = R1 @ x_cam``); ``P1``/``P2`` are the rectified projection matrices.
    In rectified pixels a point at depth ``Z`` [m] has disparity ``d = f B / Z`` along
    ``axis`` (0: horizontal rig, 1: vertical rig), ``f = P1[0, 0]``, ``B`` = baseline.
    ``fb`` is ``f B`` signed so that ``Z = fb / d`` with ``d = left − right`` along
    ``axis``; ``G`` maps a rectified left pixel ``(a, o, 1)`` (``a`` along ``axis``, ``o``
    across) times ``Z`` to the point in ``cam``: ``p_cam = Z · G @ (a, o, 1)``.
    """

    R1: Array
    R2: Array
    P1: Array
    P2: Array
    Q: Array
    axis: int
    f: float
    baseline: float
    c1: tuple[float, float]
    fb: float
    G: Array


@dataclass(frozen=True, eq=False)
class StereoRig:
    """Two cameras; ``x_right = R @ x_left + T`` (``cv2.stereoCalibrate``'s ``R``, ``T`` [m]).

    ``cam`` (the tracker frame) is the left camera's optical frame.
    """

    left: PinholeCamera
    right: PinholeCamera
    R: Array
    T: Array

    def __post_init__(self) -> None:
        for name in ("left", "right"):
            if not isinstance(getattr(self, name), PinholeCamera):
                raise InputError(
                    field=name, value=type(getattr(self, name)).__name__, expected="PinholeCamera"
                )
        R = as_array(self.R, (3, 3), "R")
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
            raise InputError(field="R", value=R, expected="a rotation matrix (orthonormal, det +1)")
        T = as_array(np.asarray(self.T, dtype=np.float64).reshape(-1), (3,), "T")
        b = float(np.linalg.norm(T))
        if not (1e-3 <= b <= 10.0):
            raise InputError(
                field="T", value=f"baseline {b:.6g} m", expected="a baseline of 1 mm to 10 m [m]"
            )
        object.__setattr__(self, "R", _frozen_array(R))
        object.__setattr__(self, "T", _frozen_array(T))

    @property
    def baseline(self) -> float:
        """Distance between the two optical centres [m]."""
        return float(np.linalg.norm(self.T))

    @property
    def T_right_cam(self) -> Array:
        """Pose of ``cam`` (left camera) in the right camera frame, 4×4 [m]."""
        out = np.eye(4)
        out[:3, :3] = self.R
        out[:3, 3] = self.T
        return out

    @property
    def T_cam_right(self) -> Array:
        """Pose of the right camera in ``cam``, 4×4 [m]."""
        out = np.eye(4)
        out[:3, :3] = self.R.T
        out[:3, 3] = -self.R.T @ self.T
        return out

    @property
    def right_center(self) -> Array:
        """Optical centre of the right camera in ``cam`` [m]."""
        return -self.R.T @ self.T

    @property
    def P_left(self) -> Array:
        """3×4 projection matrix of ideal left pixels: ``K1 [I | 0]``."""
        return self.left.K @ np.hstack([np.eye(3), np.zeros((3, 1))])

    @property
    def P_right(self) -> Array:
        """3×4 projection matrix of ideal right pixels: ``K2 [R | T]``."""
        return self.right.K @ np.hstack([self.R, self.T[:, None]])

    @property
    def fundamental(self) -> Array:
        """Fundamental matrix ``F`` of ideal pixels: ``x_rᵀ F x_l = 0``."""
        t = self.T
        tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
        return self.right.K_inv.T @ tx @ self.R @ self.left.K_inv

    def project(self, points_cam: ArrayLike, *, allow_behind: bool = False) -> tuple[Array, Array]:
        """Project ``(N, 3)`` points [m] in ``cam`` to (left px, right px), distorted pixels."""
        pts = _as_points(points_cam, 3, "points_cam")
        left = self.left.project(pts, allow_behind=allow_behind)
        right = self.right.project(pts @ self.R.T + self.T, allow_behind=allow_behind)
        return left, right

    @functools.cached_property
    def rectification(self) -> Rectification:
        """The rig's rectification (computed once, cached)."""
        R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
            self.left.K,
            self.left.dist,
            self.right.K,
            self.right.dist,
            self.left.image_size,
            np.array(self.R),
            np.array(self.T).reshape(3, 1),
            flags=cv2.CALIB_ZERO_DISPARITY,
            alpha=-1,
        )
        axis = 0 if abs(P2[0, 3]) >= abs(P2[1, 3]) else 1
        f = float(P1[0, 0])
        M = np.zeros((3, 3))  # (a, o, 1) -> normalised rectified (x, y, 1)
        M[axis, 0] = 1.0 / f
        M[axis, 2] = -P1[axis, 2] / f
        M[1 - axis, 1] = 1.0 / f
        M[1 - axis, 2] = -P1[1 - axis, 2] / f
        M[2, 2] = 1.0
        return Rectification(
            R1=_frozen_array(R1),
            R2=_frozen_array(R2),
            P1=_frozen_array(P1),
            P2=_frozen_array(P2),
            Q=_frozen_array(Q),
            axis=axis,
            f=float(P1[0, 0]),
            baseline=self.baseline,
            c1=(float(P1[0, 2]), float(P1[1, 2])),
            fb=float(-P2[axis, 3]),
            G=_frozen_array(R1.T @ M),
        )

    @functools.cached_property
    def _rectify_args(self) -> dict[str, tuple]:
        rect = self.rectification
        return {
            "left": (self.left.K.copy(), self.left.dist.copy(), rect.R1.copy(), rect.P1.copy()),
            "right": (self.right.K.copy(), self.right.dist.copy(), rect.R2.copy(), rect.P2.copy()),
        }

    def rectify_pixels(self, px: ArrayLike, side: str) -> Array:
        """Distorted pixels of camera ``side`` (``"left"``/``"right"``) → rectified pixels."""
        px = _as_points(px, 2, "px")
        if px.shape[0] == 0:
            return np.zeros((0, 2))
        args = self._rectify_args.get(side)
        if args is None:
            raise InputError(field="side", value=side, expected="'left' or 'right'")
        cam = self.left if side == "left" else self.right
        K, D, Rr, Pr = args
        out = cv2.undistortPoints(px[:, None, :], K, D, R=Rr, P=Pr, criteria=cam.undistort_criteria)
        return out.reshape(-1, 2)


def bumblebee2(skew_deg: float = 0.1) -> StereoRig:
    """The default simulated rig, modelled on the Point Grey Bumblebee2 BB2-BW-60 (paper III.B).

    640×480 monochrome, 6.0 mm lens on 7.4 µm pixels → f = 6.0/0.0074 ≈ 810.8 px,
    principal point (319.5, 239.5) on the left; 120 mm baseline (DESIGN.md's assumption),
    right camera at +x (``T = (-0.12, 0, 0)`` m).  Small realistic barrel distortion, the
    right camera's intrinsics a little different from the left, and a residual rotation of
    about ``skew_deg`` between the two cameras (as a factory calibration would find).
    """
    f = BB2_FOCAL_MM / (BB2_PIXEL_UM * 1e-3)
    left = PinholeCamera(
        K=np.array([[f, 0.0, 319.5], [0.0, f, 239.5], [0.0, 0.0, 1.0]]),
        dist=np.array([-0.060, 0.045, 0.0002, -0.0001, 0.0]),
        image_size=BB2_IMAGE_SIZE,
    )
    fr = f * 0.9985
    right = PinholeCamera(
        K=np.array([[fr, 0.0, 321.2], [0.0, fr * 1.0004, 238.6], [0.0, 0.0, 1.0]]),
        dist=np.array([-0.055, 0.040, -0.0001, 0.0002, 0.0]),
        image_size=BB2_IMAGE_SIZE,
    )
    axis = np.array([0.5, -0.7, 0.5])
    rotvec = np.deg2rad(skew_deg) * axis / np.linalg.norm(axis)
    R = from_rotvec(rotvec)[:3, :3]
    return StereoRig(left=left, right=right, R=R, T=np.array([-BB2_BASELINE_M, 0.0, 0.0]))


__all__ = [
    "BB2_BASELINE_M",
    "BB2_FOCAL_MM",
    "BB2_IMAGE_SIZE",
    "BB2_PIXEL_UM",
    "PinholeCamera",
    "Rectification",
    "StereoRig",
    "bumblebee2",
]
