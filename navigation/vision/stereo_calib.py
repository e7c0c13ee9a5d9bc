"""Stereo camera calibration from chessboard image pairs (Zhang's method, as in OpenCV).

For every pair the inner corners are found (``cv2.findChessboardCorners``) and refined to
sub-pixel accuracy (``cv2.cornerSubPix``); each camera is calibrated on its own
(``cv2.calibrateCamera``: K, distortion k1 k2 p1 p2, k3 fixed at 0 by default), then
``cv2.stereoCalibrate`` refines both cameras and the rig's ``R``, ``T`` jointly from the
pairs in which both images show the board.  The result is the :class:`StereoRig` the
tracker reads, with the RMS reprojection error and per-pair errors as quality figures.

Corner order, by geometry only (never by the brightness of a square, which glare on a
photographed board can invert).  A ``cols × rows`` grid of corners maps onto itself under
four re-orderings: as found, turned by 180°, and its two mirror images.  OpenCV may return
either camera's corners in any of them, and the stereo calibration needs corner ``k`` of
the left image and corner ``k`` of the right image to be the same physical corner.

- Left image: of the order found and its 180° turn, the one whose rows of corners run
  left to right in the image (mean step along a row has ``x > 0``; ``y > 0`` if vertical).
- Right image: the re-ordering whose corner pattern, its centroid removed, lies closest
  to the left one's.  The two cameras of a rig look at the board from nearly the same
  direction with nearly the same roll, so the right corners are the left ones shifted by
  the disparity and slightly distorted by perspective, while the wrong orders are the
  pattern turned by 180° or mirrored: on OpenCV's sample photos (tests/data) 40 to 900
  times farther off in squared distance.  This holds for any in-plane angle of the board
  and any relative roll of the cameras well below 90°.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from navigation.vision.camera import PinholeCamera, StereoRig
from navigation.vision.frames import StereoFrame, find_image_pairs, read_gray
from planning.errors import CalibrationError, InputError, ShapeError
from planning.se3 import Array

#: Fewest usable pairs (board found in both images) accepted by default.
MIN_PAIRS = 8

_FIND_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
_SUBPIX = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 60, 1e-4)
_CALIB = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 200, 1e-10)


@dataclass(frozen=True)
class Chessboard:
    """A chessboard target: ``cols × rows`` *inner* corners, ``square`` side [m]."""

    cols: int
    rows: int
    square: float

    def __post_init__(self) -> None:
        for name in ("cols", "rows"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and v >= 3):
                raise InputError(field=name, value=v, expected="an integer ≥ 3 (inner corners)")
        if self.cols == self.rows:
            raise InputError(
                field="board",
                value=f"{self.cols}x{self.rows}",
                expected="cols ≠ rows (a square board's orientation is ambiguous)",
            )
        if not (np.isfinite(self.square) and 0.001 <= self.square <= 0.5):
            raise InputError(
                field="square", value=self.square, expected="a square side of 1–500 mm, in [m]"
            )

    @property
    def pattern_size(self) -> tuple[int, int]:
        return (int(self.cols), int(self.rows))

    def object_points(self) -> np.ndarray:
        """(cols·rows, 3) float32 corner positions [m] in the board frame, OpenCV order."""
        j, i = np.mgrid[0 : self.rows, 0 : self.cols]
        pts = np.stack([i.ravel(), j.ravel(), np.zeros(i.size)], axis=1) * self.square
        return pts.astype(np.float32)


@dataclass(frozen=True)
class StereoCalibrationResult:
    """Outcome of :func:`calibrate_stereo`.

    Attributes:
        rig: The calibrated rig (``T`` [m]).
        rms_px: RMS reprojection error of ``cv2.stereoCalibrate`` over all corners of
            both cameras [px].
        rms_left_px: RMS of the left single-camera calibration [px].
        rms_right_px: RMS of the right single-camera calibration [px].
        per_view_errors_px: (n_used, 2) RMS per pair, left and right [px].
        pairs_used: Names of the pairs used.
        pairs_rejected: Names of the pairs where a board was missing in either image.
    """

    rig: StereoRig
    rms_px: float
    rms_left_px: float
    rms_right_px: float
    per_view_errors_px: Array
    pairs_used: tuple[str, ...]
    pairs_rejected: tuple[str, ...] = field(default_factory=tuple)

    @property
    def verdict(self) -> str:
        """``"good"`` (RMS < 0.5 px), ``"fair"`` (< 1 px) or ``"poor"``."""
        return "good" if self.rms_px < 0.5 else "fair" if self.rms_px < 1.0 else "poor"


def find_board(image: np.ndarray, board: Chessboard) -> np.ndarray | None:
    """Sub-pixel inner corners ``(cols·rows, 2)`` float32 [px] of ``board``, or ``None``."""
    if not isinstance(image, np.ndarray) or image.ndim != 2 or image.dtype != np.uint8:
        raise ShapeError(
            field="image",
            value=f"{getattr(image, 'shape', None)} {getattr(image, 'dtype', type(image))}",
            expected="a 2-D uint8 image",
        )
    found, corners = cv2.findChessboardCorners(image, board.pattern_size, flags=_FIND_FLAGS)
    if not found or corners is None:
        return None
    corners = corners.reshape(-1, 2).astype(np.float32)
    grid = corners.reshape(board.rows, board.cols, 2)
    spacing = min(
        float(np.median(np.linalg.norm(np.diff(grid, axis=1), axis=2))),
        float(np.median(np.linalg.norm(np.diff(grid, axis=0), axis=2))),
    )
    half = int(np.clip(0.4 * spacing, 2, 11))
    refined = cv2.cornerSubPix(image, corners.reshape(-1, 1, 2), (half, half), (-1, -1), _SUBPIX)
    return refined.reshape(-1, 2)


def _orders(corners: np.ndarray, board: Chessboard) -> tuple[np.ndarray, ...]:
    """The four orders of a ``cols × rows`` corner grid: as is, 180°, mirrored across rows, cols."""
    g = corners.reshape(board.rows, board.cols, 2)
    return tuple(
        np.ascontiguousarray(v).reshape(-1, 2) for v in (g, g[::-1, ::-1], g[:, ::-1], g[::-1, :])
    )


def _canonical(corners: np.ndarray, board: Chessboard) -> np.ndarray:
    """Order one image's corners so that the rows of corners run left to right.

    Of the order found and its 180° turn, returns the one whose mean step along a row
    of corners points to the image's right (``x > 0``, or ``y > 0`` for a vertical row).
    """
    g = corners.reshape(board.rows, board.cols, 2).astype(np.float64)
    step = np.diff(g, axis=1).mean(axis=(0, 1))
    keep = step[0] > 0 or (step[0] == 0 and step[1] > 0)
    return corners if keep else np.ascontiguousarray(corners[::-1])


def _orient_pair(
    left: np.ndarray, right: np.ndarray, board: Chessboard
) -> tuple[np.ndarray, np.ndarray]:
    """Put a pair's corners in one order: the left canonical, the right matched to it.

    The right order is the one of :func:`_orders` whose centred corner pattern is
    nearest (least squares) to the centred left pattern; see the module docstring.
    """
    left = _canonical(left, board)
    ref = left - left.mean(axis=0)
    candidates = _orders(right, board)
    costs = [float(np.sum((c - c.mean(axis=0) - ref) ** 2)) for c in candidates]
    return left, candidates[int(np.argmin(costs))]


def calibrate_stereo(
    pairs: Sequence[StereoFrame | tuple[np.ndarray, np.ndarray]],
    board: Chessboard,
    *,
    names: Sequence[str] | None = None,
    min_pairs: int = MIN_PAIRS,
    fix_k3: bool = True,
    max_rms_px: float = 2.0,
) -> StereoCalibrationResult:
    """Calibrate a stereo rig from chessboard image pairs.

    Args:
        pairs: Stereo frames or ``(left, right)`` uint8 image pairs, all of one size.
        board: The chessboard (inner corners, square side [m]).
        names: A name per pair for the report (default: the pair index).
        min_pairs: Fewest pairs with the board found in both images.
        fix_k3: Keep the 6th-order radial term at 0 (recommended below ~20 views).
        max_rms_px: Refuse a result whose stereo RMS exceeds this [px].

    Returns:
        The rig and its quality figures.

    Raises:
        CalibrationError: Fewer than ``min_pairs`` usable pairs (the message gives how
            many were found), or an RMS above ``max_rms_px``.
        ShapeError: Images of different sizes or not 2-D uint8.
        InputError: ``names`` not one per pair, or ``min_pairs`` below 3.
    """
    if names is None:
        names = [str(i) for i in range(len(pairs))]
    if len(names) != len(pairs):
        raise InputError(
            field="names", value=f"{len(names)} names", expected=f"one per pair ({len(pairs)})"
        )
    if min_pairs < 3:
        raise InputError(field="min_pairs", value=min_pairs, expected="≥ 3")
    size: tuple[int, int] | None = None
    img_l_pts: list[np.ndarray] = []
    img_r_pts: list[np.ndarray] = []
    used: list[str] = []
    rejected: list[str] = []
    for name, pair in zip(names, pairs):
        left, right = (pair.left, pair.right) if isinstance(pair, StereoFrame) else pair
        for side, img in (("left", left), ("right", right)):
            if not isinstance(img, np.ndarray) or img.ndim != 2 or img.dtype != np.uint8:
                raise ShapeError(
                    f"pair {name}",
                    field=side,
                    value=f"{getattr(img, 'shape', None)} {getattr(img, 'dtype', type(img))}",
                    expected="a 2-D uint8 image",
                )
            this = (img.shape[1], img.shape[0])
            if size is None:
                size = this
            elif this != size:
                raise ShapeError(
                    f"pair {name}", field=side, value=f"size {this}", expected=f"size {size}"
                )
        cl = find_board(left, board)
        cr = find_board(right, board) if cl is not None else None
        if cl is None or cr is None:
            rejected.append(name)
            continue
        cl, cr = _orient_pair(cl, cr, board)
        img_l_pts.append(cl.reshape(-1, 1, 2))
        img_r_pts.append(cr.reshape(-1, 1, 2))
        used.append(name)
    if len(used) < min_pairs:
        raise CalibrationError(
            f"chessboard {board.cols}x{board.rows} found in both images of {len(used)} of "
            f"{len(pairs)} pairs; need at least {min_pairs}",
            field="images",
            value=f"{len(used)} usable pairs",
            expected=f"≥ {min_pairs} pairs with the board visible in both images",
        )
    if size is None:  # pragma: no cover - min_pairs ≥ 3 pairs were read
        raise CalibrationError("no images")
    obj = [board.object_points().reshape(-1, 1, 3)] * len(used)
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    rms_l, K1, D1, _, _ = cv2.calibrateCamera(obj, img_l_pts, size, None, None, flags=flags)
    rms_r, K2, D2, _, _ = cv2.calibrateCamera(obj, img_r_pts, size, None, None, flags=flags)
    out = cv2.stereoCalibrateExtended(
        obj,
        img_l_pts,
        img_r_pts,
        K1,
        D1,
        K2,
        D2,
        size,
        None,
        None,
        flags=flags | cv2.CALIB_USE_INTRINSIC_GUESS,
        criteria=_CALIB,
    )
    rms, K1, D1, K2, D2, R, T = out[:7]
    per_view = np.asarray(out[11], dtype=np.float64).reshape(-1, 2)
    if not (np.isfinite(rms) and rms <= max_rms_px):
        raise CalibrationError(
            "stereo calibration did not converge to a usable rig",
            field="rms_px",
            value=float(rms),
            expected=f"≤ {max_rms_px} px",
        )
    try:
        rig = StereoRig(
            left=PinholeCamera(K=K1, dist=D1.ravel()[:5], image_size=size),
            right=PinholeCamera(K=K2, dist=D2.ravel()[:5], image_size=size),
            R=R,
            T=T.ravel(),
        )
    except InputError as exc:
        raise CalibrationError(f"calibrated rig is not valid: {exc}") from None
    return StereoCalibrationResult(
        rig=rig,
        rms_px=float(rms),
        rms_left_px=float(rms_l),
        rms_right_px=float(rms_r),
        per_view_errors_px=per_view,
        pairs_used=tuple(used),
        pairs_rejected=tuple(rejected),
    )


#: Photographed pairs as other tools name them: ``left01.jpg`` / ``right01.jpg``...
_PHOTO_RE = re.compile(r"^(left|right)_?(\d+)\.(png|jpe?g|bmp|tiff?)$", re.IGNORECASE)


def _photo_pairs(directory: Path) -> list[tuple[str, Path, Path]]:
    """``(NN, left, right)`` for ``leftNN.jpg``/``rightNN.jpg`` (also ``.png``...), by number."""
    found: dict[str, dict[str, Path]] = {}
    for entry in directory.iterdir():
        m = _PHOTO_RE.match(entry.name)
        if m and entry.is_file():
            found.setdefault(m.group(2), {})[m.group(1).lower()] = entry
    pairs = [(k, v["left"], v["right"]) for k, v in found.items() if len(v) == 2]
    return sorted(pairs, key=lambda item: (int(item[0]), item[0]))


def calibrate_stereo_dir(
    directory: str | os.PathLike[str], board: Chessboard, **kwargs: object
) -> StereoCalibrationResult:
    """:func:`calibrate_stereo` on the image pairs of a directory.

    The pairs are ``left_NNN.png`` / ``right_NNN.png`` (the frame files of dentnav); a
    directory without any is read as photographs named ``leftNN.jpg`` / ``rightNN.jpg``
    (or ``left_NN``, ``.png``, ``.jpeg``, ``.bmp``, ``.tif``; colour converted to grey),
    as OpenCV's calibration samples are.  Keyword arguments go to :func:`calibrate_stereo`.

    Raises:
        FileAccessError: ``directory`` does not exist.
        CalibrationError: No pairs in it, or the calibration failed.
    """
    found = find_image_pairs(directory)
    to_gray = False
    if not found:
        found, to_gray = _photo_pairs(Path(directory)), True
    if not found:
        raise CalibrationError(
            f"no left_NNN.png/right_NNN.png (or leftNN.jpg/rightNN.jpg) pairs in {directory}",
            field="images",
            value=str(directory),
            expected="a directory of left_NNN.png / right_NNN.png pairs",
        )
    pairs = [
        (
            read_gray(lp, field=lp.name, to_gray=to_gray),
            read_gray(rp, field=rp.name, to_gray=to_gray),
        )
        for _, lp, rp in found
    ]
    return calibrate_stereo(pairs, board, names=[n for n, _, _ in found], **kwargs)  # type: ignore[arg-type]


__all__ = [
    "MIN_PAIRS",
    "Chessboard",
    "StereoCalibrationResult",
    "calibrate_stereo",
    "calibrate_stereo_dir",
    "find_board",
]
