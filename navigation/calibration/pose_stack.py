"""A stack of tracked poses ``T_cam_marker`` (N, 4, 4): validation and files.

Shared by the calibrations that consume many poses of one marker (pivot calibration, paper
eq. 3; later hand-eye).  Translations in metres in memory.

* :func:`as_pose_stack` — exact, vectorised rigidity check of every pose (the first bad one
  is reported by :func:`planning.se3.validate_transform` as ``T_cam_marker[k]``).
* :func:`rows_rigid` — a fast sufficient test on flat (N, 16) rows for callers that already
  hold the row moments; on ``False`` call :func:`as_pose_stack` for the exact verdict.
* :func:`load_poses` / :func:`save_poses` — whitespace text of stacked 4×4 rows (4 lines per
  pose; a directory of such files is read in name order, the layout of scikit-surgery's
  recorded pivot data) or ``.npy`` (N, 4, 4); stored translations in mm by default.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from navigation.markers.pose import MarkerPose
from planning import se3
from planning.atomic import atomic_write_text
from planning.errors import (
    FileAccessError,
    FileFormatError,
    InputError,
    ShapeError,
    TransformError,
)
from planning.se3 import Array

#: Default tolerance on ``max|RᵀR − I|`` and the last row (6-digit text files pass).
POSE_ORTHO_TOL = 1e-5


def as_pose_stack(
    poses: ArrayLike | Sequence[MarkerPose], name: str = "T_cam_marker", tol: float = POSE_ORTHO_TOL
) -> Array:
    """Validate tracked poses and return them as an (N, 4, 4) float64 array [m].

    Accepts an (N, 4, 4) array, a sequence of 4×4 arrays or of :class:`MarkerPose` (each
    must carry a pose).  The rigidity test is vectorised; the first offending pose is
    reported through :func:`planning.se3.validate_transform` as ``name[k]``.
    """
    if isinstance(poses, Sequence) and len(poses) and isinstance(poses[0], MarkerPose):
        mats = []
        for k, mp in enumerate(poses):
            if not isinstance(mp, MarkerPose) or not mp.has_pose:
                what = mp.status.value if isinstance(mp, MarkerPose) else type(mp).__name__
                raise InputError(
                    field=f"{name}[{k}]", value=what, expected="a MarkerPose with a pose"
                )
            mats.append(mp.T_cam_marker)
        poses = mats
    try:
        T = np.asarray(poses, dtype=np.float64)
    except (TypeError, ValueError):
        raise ShapeError(field=name, value=poses, expected="numeric (N, 4, 4) poses") from None
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ShapeError(field=name, value=f"shape {T.shape}", expected="shape (N, 4, 4)")
    finite = np.isfinite(T).all(axis=(1, 2))
    R = T[:, :3, :3]
    with np.errstate(invalid="ignore"):
        err = np.abs(np.einsum("kji,kjl->kil", R, R) - np.eye(3)).max(axis=(1, 2), initial=0.0)
        last = np.abs(T[:, 3] - (0.0, 0.0, 0.0, 1.0)).max(axis=1, initial=0.0)
    bad = ~finite | ~(err <= tol) | ~(last <= tol)
    if len(T) and not bad.any():
        bad = np.linalg.det(R) < 0
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        se3.validate_transform(T[k], f"{name}[{k}]", tol)
        raise TransformError(field=f"{name}[{k}]", value=T[k], expected="a rigid transform")
    return T


# Fast path.  Every per-pose test is a quadratic form in the pose entries, so one product
# of the pose rows gives them all.  With y = (R00 … R22, T33), a pose is rigid when
#   (RᵀR)_ab − δ_ab T33² = 0   and   (r0 × r1)_j − R2j T33 = 0   (third row = cross product,
# which excludes reflections), plus the last row [0, 0, 0, 1] (checked through the means).
def _ix(i: int, j: int) -> int:
    return 4 * i + j  # T[i, j] in the flat 16-vector


_Y = np.array([_ix(i, j) for i in range(3) for j in range(3)] + [15])
_W = np.zeros((10, 10, 9))
for _q, (_a, _b) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
    for _i in range(3):
        _W[3 * _i + _a, 3 * _i + _b, _q] += 1.0
    _W[9, 9, _q] -= float(_a == _b)
for _j in range(3):
    _j1, _j2 = (_j + 1) % 3, (_j + 2) % 3
    _W[_j1, 3 + _j2, 6 + _j] += 1.0
    _W[_j2, 3 + _j1, 6 + _j] -= 1.0
    _W[6 + _j, 9, 6 + _j] -= 1.0
_W = _W + _W.transpose(1, 0, 2)  # symmetric: keep each product y_p y_q (p ≤ q) once
_PQ = np.array([(p, q) for p in range(10) for q in range(p, 10) if np.any(_W[p, q])]).T
_WPQ = np.ascontiguousarray(
    np.stack([_W[p, q] * (0.5 if p == q else 1.0) for p, q in _PQ.T], axis=1)
)  # (9, n_pairs)


def rows_rigid(X: Array, mean: Array, G: Array, tol: float) -> bool:
    """Fast sufficient test that every row of ``X`` (N, 16 = flattened 4×4) is a finite rigid
    transform within ``tol``, given ``mean = mean_k x_k`` and ``G = mean_k x_k x_kᵀ``.

    The last row is tested through its mean-square deviation (≤ tol²/N implies each ≤ tol),
    the rotation blocks through the quadratic forms above.  ``False`` does not prove a bad
    pose: call :func:`as_pose_stack` for the exact verdict (it names the first bad pose)."""
    n = len(X)
    last = G[12, 12] + G[13, 13] + G[14, 14] + G[15, 15] - 2.0 * mean[15] + 1.0
    if not (n * last <= tol * tol and math.isfinite(G[3, 3] + G[7, 7] + G[11, 11])):
        return False
    Y = X.T[_Y]  # (10, N)
    Z = _WPQ @ (Y[_PQ[0]] * Y[_PQ[1]])
    return bool(np.abs(Z).max() <= tol)  # NaN compares false


_SCALE = {"mm": 1e-3, "m": 1.0}


def _parse_text(path: Path) -> Array:
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise FileFormatError("not a text file of 4×4 rows", path=path) from None
    rows = []
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        words = line.replace(",", " ").split()
        try:
            values = [float(w) for w in words]
        except ValueError:
            raise FileFormatError(
                field=f"line {lineno}", value=line, expected="4 numbers", path=path
            ) from None
        if len(values) != 4:
            raise FileFormatError(
                field=f"line {lineno}", value=f"{len(values)} numbers", expected="4", path=path
            )
        rows.append(values)
    if not rows or len(rows) % 4:
        raise FileFormatError(
            field="rows", value=len(rows), expected="a non-zero multiple of 4", path=path
        )
    return np.asarray(rows).reshape(-1, 4, 4)


def load_poses(path: str | os.PathLike[str], units: str = "mm") -> Array:
    """Read tracked poses and return (N, 4, 4) with translations in metres.

    ``path``: a text file of stacked 4×4 rows (whitespace or commas, ``#`` comments and blank
    lines ignored), a directory of such files (read in name order), or a ``.npy`` of shape
    (N, 4, 4).  ``units`` is the unit of the stored translations (``mm`` or ``m``).
    Rigidity is checked by :meth:`PivotMethod.solve`, not here.
    """
    if units not in _SCALE:
        raise InputError(field="units", value=units, expected="'mm' or 'm'")
    path = Path(path)
    if path.is_dir():
        files = sorted(f for f in path.iterdir() if f.is_file() and not f.name.startswith("."))
        if not files:
            raise FileFormatError("directory holds no pose files", path=path)
        T = np.concatenate([_parse_text(f) for f in files])
    elif not path.is_file():
        raise FileAccessError(field="path", value=str(path), expected="an existing file")
    elif path.suffix == ".npy":
        try:
            T = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as exc:
            raise FileFormatError(f"unreadable .npy ({exc})", path=path) from None
        if T.ndim != 3 or T.shape[1:] != (4, 4) or not np.issubdtype(T.dtype, np.number):
            raise FileFormatError(
                field="array", value=f"{T.dtype} {T.shape}", expected="numbers (N, 4, 4)", path=path
            )
        T = T.astype(np.float64)
    else:
        T = _parse_text(path)
    T = T.copy()
    T[:, :3, 3] *= _SCALE[units]
    return T


def save_poses(path: str | os.PathLike[str], T_cam_marker: ArrayLike, units: str = "mm") -> Path:
    """Write (N, 4, 4) poses [m] atomically as stacked 4×4 text rows in ``units``."""
    if units not in _SCALE:
        raise InputError(field="units", value=units, expected="'mm' or 'm'")
    T = np.array(_stack(T_cam_marker))
    T[:, :3, 3] /= _SCALE[units]
    lines = [" ".join(f"{v:.12g}" for v in row) for row in T.reshape(-1, 4)]
    return atomic_write_text(path, "\n".join(lines) + "\n")


def _stack(T: ArrayLike) -> Array:
    arr = np.asarray(T, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise ShapeError(field="T_cam_marker", value=f"shape {arr.shape}", expected="(N, 4, 4)")
    return arr
