"""Simulated chessboard views for the stereo calibration (the target of
:func:`navigation.vision.stereo_calib.calibrate_stereo`).

The board frame has its origin at the first inner corner, x along the ``cols`` corners,
y along the ``rows`` corners, z out of the back of the board; inner corner ``(i, j)`` is
at ``(i·square, j·square, 0)`` [m].  The square diagonally outside corner 0 is black and
one square of white margin surrounds the pattern.  Lens distortion is exact: the image is
drawn by intersecting each pixel's undistorted ray with the board plane.
"""

from __future__ import annotations

import numpy as np

from navigation.vision.camera import PinholeCamera, StereoRig
from planning.errors import InputError
from planning.se3 import Array


def pixel_rays(cache: dict[str, Array], key: str, cam: PinholeCamera) -> Array:
    """(H, W, 2) undistorted normalised coordinates of every pixel centre (cached by ``key``)."""
    rays = cache.get(key)
    if rays is None:
        ys, xs = np.mgrid[0 : cam.height, 0 : cam.width].astype(np.float64)
        px = np.stack([xs.ravel(), ys.ravel()], axis=1)
        rays = cam.normalize(px).reshape(cam.height, cam.width, 2)
        cache[key] = rays
    return rays


def board_image(
    cam: PinholeCamera,
    rays: Array,
    T_x_board: Array,
    cols: int,
    rows: int,
    square: float,
    white: float,
    black: float,
    surround: float,
) -> Array:
    """Ideal (noise-free, unblurred) image [gray levels] of a chessboard at ``T_x_board``.

    ``rays`` are the pixels' undistorted normalised coordinates (:func:`pixel_rays`):
    each pixel's ray meets the board plane at board coordinates ``(u, v)`` [m], and the
    pattern (and its border) is box-filtered over the pixel's footprint on the board.
    """
    rx, ry = rays[..., 0], rays[..., 1]
    Rb, o = T_x_board[:3, :3], T_x_board[:3, 3]
    n = Rb[:, 2]
    denom = n[0] * rx + n[1] * ry + n[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = float(n @ o) / denom
    hit = np.isfinite(s) & (s > 0)
    s = np.where(hit, s, 0.0)
    # Board coordinates of the hit point p = s·(rx, ry, 1): u = a_u·(p − o).
    au, av = Rb[:, 0], Rb[:, 1]
    u = s * (au[0] * rx + au[1] * ry + au[2]) - float(au @ o)
    v = s * (av[0] * rx + av[1] * ry + av[2]) - float(av @ o)
    # Footprint of one pixel on the board (for the box filter of the edges).
    fu = np.hypot(*np.gradient(u)) + 1e-12
    fv = np.hypot(*np.gradient(v)) + 1e-12
    tu = np.clip(2.0 * _tri(u / square, cols) * square / fu, -1.0, 1.0)
    tv = np.clip(2.0 * _tri(v / square, rows) * square / fv, -1.0, 1.0)
    black_cov = 0.5 * (1.0 + tu * tv)  # checker: +1 = black where floor(u)+floor(v) even
    pattern_cov = _box(u, -square, cols * square, fu) * _box(v, -square, rows * square, fv)
    board_cov = _box(u, -2 * square, (cols + 1) * square, fu) * _box(
        v, -2 * square, (rows + 1) * square, fv
    )
    img = surround + (white - surround) * board_cov - (white - black) * pattern_cov * black_cov
    return np.where(hit, img, surround)


def _box(t: Array, lo: float, hi: float, foot: Array) -> Array:
    """Fraction of a pixel of footprint ``foot`` covered by the interval ``[lo, hi]``."""
    return np.clip(0.5 + np.minimum(t - lo, hi - t) / foot, 0.0, 1.0)


def _tri(t: Array, n_lines: int) -> Array:
    """Signed distance (in squares) to the nearest *inner* grid line ``0 … n_lines − 1``,
    with the sign ``(−1)^floor(t)`` of the square (the outer border is not a checker edge)."""
    t = np.clip(t, -1.0, n_lines - 1e-9)  # beyond the pattern: continue its outer squares
    a = np.floor(t)
    k = np.clip(np.rint(t), 0.0, n_lines - 1.0)
    dist = np.abs(t - k)
    return np.where(np.mod(a, 2.0) == 0.0, dist, -dist)


def chessboard_poses(
    rig: StereoRig,
    cols: int,
    rows: int,
    square: float,
    n: int,
    seed: int = 0,
    depth: tuple[float, float] = (0.4, 0.7),
    max_tilt_deg: float = 35.0,
    margin_px: float = 25.0,
) -> list[Array]:
    """``n`` random poses ``T_cam_board`` [m] of a chessboard fully visible in both cameras.

    The board centre is at a depth in ``depth`` [m], tilted up to ``max_tilt_deg`` about
    the image axes and turned up to ±25° in plane; every corner of the board (margin
    included) images at least ``margin_px`` inside both images.  Seeded.
    """
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    s = square
    outline = np.array(
        [
            [-2 * s, -2 * s, 0],
            [(cols + 1) * s, -2 * s, 0],
            [-2 * s, (rows + 1) * s, 0],
            [(cols + 1) * s, (rows + 1) * s, 0],
        ]
    )
    centre = np.array([(cols - 1) * s / 2, (rows - 1) * s / 2, 0.0])
    poses: list[Array] = []
    for _ in range(200 * max(n, 1)):
        if len(poses) == n:
            break
        tilt = np.deg2rad(max_tilt_deg)
        rot = Rotation.from_euler(
            "xyz", [rng.uniform(-tilt, tilt), rng.uniform(-tilt, tilt), rng.uniform(-0.44, 0.44)]
        ).as_matrix()
        z = rng.uniform(*depth)
        # Aim the board centre between the two cameras' views.
        cx = rng.uniform(-0.12, 0.12) * z
        cy = rng.uniform(-0.09, 0.09) * z
        T = np.eye(4)
        T[:3, :3] = rot
        T[:3, 3] = np.array([cx + 0.5 * rig.right_center[0], cy, z]) - rot @ centre
        pts = outline @ rot.T + T[:3, 3]
        if np.any(pts[:, 2] <= 0.05):
            continue
        pl, pr = rig.project(pts)
        if rig.left.in_image(pl, margin_px).all() and rig.right.in_image(pr, margin_px).all():
            poses.append(T)
    if len(poses) < n:
        raise InputError(
            field="depth", value=depth, expected=f"a range where {n} boards fit both images"
        )
    return poses


__all__ = ["board_image", "chessboard_poses", "pixel_rays"]
