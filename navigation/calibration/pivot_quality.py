"""Pivot-calibration results, quality figures and input checks (paper eq. 3).

Shared by the solvers of :mod:`navigation.calibration.pivot` (which re-exports every public name here).
Figures in every :class:`PivotResult` (SI units):

* residual of pose k: ``e_k = ‖R_k b_tip + p_k − b_post‖`` [m] (the tip's distance from the
  pivot point); ``rms = sqrt(mean_k e_k²)`` over the poses used (the inliers).
  scikit-surgery's ``residual_error`` is the RMS over the 3N *components* instead, i.e.
  ``rms / √3`` for the same solution.
* ``rotation_spread`` [rad]: the largest angle between a used pose's rotation and their
  chordal mean rotation (the SVD projection of ``Σ R_k``).  The largest pairwise angle is at
  most twice this.
* ``condition``: the 2-norm condition number of the stacked 3N×6 matrix of eq. 3,
  ``sqrt((1 + σ₁)/(1 − σ₁))`` with ``σ₁`` the largest singular value of ``R̄``.  It is
  infinite when every rotation shares one axis (the tip component along it is unobservable);
  ``condition ≈ 2/φ`` where ``φ`` [rad] is the RMS rotation about the least-excited axis.

:class:`PoseMoments` holds the means of the flattened pose rows (N, 16) from which eq. 3's
Schur complement, the condition and the spread all follow; :func:`pose_rows` validates the
input poses (shape, rigidity, units, count) and returns the rows with their moments.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from navigation.calibration.pose_stack import as_pose_stack, rows_rigid
from navigation.markers.pose import MarkerPose
from planning import se3
from planning.errors import GeometryError, ShapeError, UnitsError
from planning.se3 import Array

#: Translations beyond this [m] are taken as a units mistake (mm given where m is expected).
MAX_PLAUSIBLE_TRANSLATION = 10.0


class Verdict(str, enum.Enum):
    """Quality of a calibration (thresholds in :class:`QualityThresholds`)."""

    GOOD = "good"
    MARGINAL = "marginal"
    POOR = "poor"


@dataclass(frozen=True)
class QualityThresholds:
    """Verdict rules: *poor* when ``rms > marginal_rms``; *marginal* when ``rms > good_rms``,
    the spread is below ``good_spread`` or fewer than ``good_inlier_fraction`` of the poses
    are inliers; *good* otherwise.  [m], [rad]."""

    good_rms: float = 1.0e-3
    marginal_rms: float = 2.0e-3
    good_spread: float = math.radians(25.0)
    good_inlier_fraction: float = 0.8

    def verdict(self, rms: float, spread: float, inlier_fraction: float) -> Verdict:
        """The :class:`Verdict` for these figures ([m], [rad], fraction in [0, 1])."""
        if rms > self.marginal_rms:
            return Verdict.POOR
        if (
            rms > self.good_rms
            or spread < self.good_spread
            or inlier_fraction < self.good_inlier_fraction
        ):
            return Verdict.MARGINAL
        return Verdict.GOOD


class PivotResult(NamedTuple):
    """Outcome of a pivot calibration (see the module docstring for the definitions).

    ``tip_offset`` [m] is ``b_tip`` in the marker frame, ``pivot_point`` [m] is ``b_post``
    in ``cam``; ``residuals`` [m] has one entry per input pose (outliers included);
    ``inliers`` marks the poses used for the fit and for ``rms``, ``rotation_spread`` and
    ``condition``.
    """

    method: str
    tip_offset: Array
    pivot_point: Array
    rms: float
    residuals: Array
    rotation_spread: float
    condition: float
    inliers: Array
    verdict: Verdict

    @property
    def n_poses(self) -> int:
        return len(self.residuals)

    @property
    def n_inliers(self) -> int:
        return int(np.count_nonzero(self.inliers))

    def T_marker_tip(self, axis: ArrayLike | None = None) -> Array:
        """``T_marker_tip`` [m]: origin at the tip; z along ``axis`` (marker frame) when
        given, else the marker's own axes (a pivot fixes the tip position only)."""
        if axis is None:
            return se3.make_transform(None, self.tip_offset)
        return se3.frame_from_z(axis, self.tip_offset)


def rotation_spread(R: Array) -> float:
    """Largest angle [rad] between one of the rotations ``R`` (N, 3, 3) and their chordal mean."""
    mean = se3.orthonormalize(R.sum(axis=0))
    cos = (np.einsum("ij,kij->k", mean, R) - 1.0) / 2.0
    return float(np.arccos(np.clip(cos.min(), -1.0, 1.0)))


def system_condition(R: Array) -> float:
    """Condition number of the stacked eq.-3 matrix ``[R_k −I]`` (closed form, see module)."""
    s1 = float(np.linalg.svd(R.mean(axis=0), compute_uv=False)[0])
    gap = 1.0 - s1
    return math.inf if gap <= 0.0 else math.sqrt((1.0 + s1) / gap)


#: Pose rows are flat (N, 16): T[i, j] is column 4 i + j.  Columns of R (row-major) and p.
ROT_COLS = np.array([4 * i + j for i in range(3) for j in range(3)])
POS_COLS = np.array([3, 7, 11])
_RTP = (  # G[_RTP].sum(1) = mean_k R_kᵀ p_k with G = mean_k x_k x_kᵀ
    np.array([[4 * j + i for j in range(3)] for i in range(3)]),
    np.array([[4 * j + 3 for j in range(3)] for i in range(3)]),
)


def _det3(m: Array) -> float:
    (a, b, c), (d, e, f), (g, h, i) = m.tolist()
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


class PoseMoments:
    """Means of the pose rows and what eq. 3 derives from them: the Schur complement
    ``M = I − R̄ᵀR̄`` (eigen-decomposed), ``condition``, chordal mean and ``spread``."""

    def __init__(self, X: Array, mean: Array | None = None, G: Array | None = None) -> None:
        n = len(X)
        if mean is None or G is None:
            mean, G = np.full(n, 1.0 / n) @ X, X.T @ X / n
        self.Rm = mean[ROT_COLS].reshape(3, 3)
        self.pm = mean[POS_COLS]
        self.rms_translation = math.sqrt(max(G[3, 3] + G[7, 7] + G[11, 11], 0.0))
        self.rhs = self.Rm.T @ self.pm - G[_RTP].sum(axis=1)
        self.lam, self.V = np.linalg.eigh(np.eye(3) - self.Rm.T @ self.Rm)
        lam0 = float(self.lam[0])
        s1 = math.sqrt(max(1.0 - lam0, 0.0))
        self.condition = (1.0 + s1) / math.sqrt(lam0) if lam0 > 0 else math.inf
        if float(self.lam[2]) < 1.0 and _det3(self.Rm) > 0:
            polar = self.Rm @ (self.V / np.sqrt(1.0 - self.lam)) @ self.V.T  # U Vᵀ of R̄
        else:
            polar = se3.orthonormalize(self.Rm)
        w = np.zeros(16)
        w[ROT_COLS] = polar.ravel()
        cos = ((X @ w).min() - 1.0) / 2.0
        self.spread = math.acos(min(max(float(cos), -1.0), 1.0))

    def solve(self) -> tuple[Array, Array]:
        """Least-squares ``(b_tip, b_post)`` of eq. 3."""
        b_tip = self.V @ ((self.V.T @ self.rhs) / self.lam)
        return b_tip, self.Rm @ b_tip + self.pm


def tip_residuals(X: Array, b_tip: Array, b_post: Array) -> Array:
    """``‖R_k b_tip + p_k − b_post‖`` [m] for every row of ``X`` (N, 16)."""
    d = (X.reshape(-1, 4) @ np.append(b_tip, 1.0)).reshape(-1, 4)[:, :3] - b_post
    return np.sqrt(np.einsum("ij,ij->i", d, d))


def pose_rows(
    T_cam_marker: ArrayLike | Sequence[MarkerPose], *, min_poses: int, method: str, ortho_tol: float
) -> tuple[Array, PoseMoments]:
    """Validated pose rows ``X`` (N, 16) and their :class:`PoseMoments`.

    Raises :class:`ShapeError`/:class:`TransformError` on malformed poses,
    :class:`UnitsError` on translations that look like mm and :class:`GeometryError` on
    fewer than ``min_poses`` poses (``method`` names the calibration in the message).
    """
    T = T_cam_marker
    if not (isinstance(T, np.ndarray) and T.dtype == np.float64 and T.ndim == 3):
        T = as_pose_stack(T, tol=ortho_tol)
    if T.shape[1:] != (4, 4):
        raise ShapeError(field="T_cam_marker", value=f"shape {T.shape}", expected="(N, 4, 4)")
    n = len(T)
    if n < min_poses:
        raise GeometryError(
            field="T_cam_marker",
            value=f"{n} poses",
            expected=f"at least {min_poses} poses for {method} pivot calibration",
        )
    X = np.ascontiguousarray(T).reshape(n, 16)
    with np.errstate(invalid="ignore", over="ignore"):  # inf/NaN poses: refused below
        mean, G = np.full(n, 1.0 / n) @ X, X.T @ X / n
        rigid = rows_rigid(X, mean, G, ortho_tol)
    if not rigid:
        as_pose_stack(T, tol=ortho_tol)  # raises on the first bad pose
    mom = PoseMoments(X, mean, G)
    if mom.rms_translation > MAX_PLAUSIBLE_TRANSLATION:
        raise UnitsError(
            field="T_cam_marker translations",
            value=f"RMS {mom.rms_translation:.4g} m",
            expected=f"metres (≤ {MAX_PLAUSIBLE_TRANSLATION:g} m); were mm given?",
        )
    return X, mom
