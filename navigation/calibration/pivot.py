"""Tool-tip (pivot) calibration, paper III.B.2.a and eq. 3.

The tool is pivoted about a fixed divot while the tracker reports the marker pose
``T_cam_marker,k = (R_k, p_k)``.  The tip ``b_tip`` (marker frame) stays on the pivot
point ``b_post`` (camera frame)::

    R_k · b_tip + p_k = b_post        ⇔        [R_k  −I] [b_tip; b_post] = −p_k     (eq. 3)

Three solvers share one interface, :meth:`PivotMethod.solve`:

* :class:`AlgebraicPivot` — the linear least squares of eq. 3 (Yaniv 2015, "algebraic one
  step").  Solved exactly through its 3×3 Schur complement: eliminating ``b_post`` gives
  ``N (I − R̄ᵀR̄) b_tip = −Σ R_kᵀ p_k + N R̄ᵀ p̄`` with ``R̄ = mean R_k`` and ``p̄ = mean p_k``,
  then ``b_post = R̄ b_tip + p̄``; no 3N×6 matrix is formed.
* :class:`SpherePivot` — the marker origins lie on a sphere about the pivot: a geometric
  sphere fit gives ``b_post``, then ``b_tip = mean_k R_kᵀ (b_post − p_k)``.
* :class:`RobustPivot` — RANSAC on minimal 3-pose samples of the algebraic solver, then
  iterative re-fitting on the inliers (poses whose residual is ≤ ``threshold``).

The result type, its quality figures (residuals, ``rms``, ``rotation_spread``,
``condition``, verdict) and the input checks live in :mod:`navigation.calibration.pivot_quality`;
:class:`PivotSimulation` (seeded noisy pivoting sessions, LED noise refit by SVD, for tests,
examples and benchmarks) in :mod:`navigation.sim.pivot`.  The result types are re-exported
here; the simulation is not (product code imports no simulation).

Poses come as (N, 4, 4) arrays, MarkerPoses, or from files through
:func:`navigation.calibration.pose_stack.load_poses`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from navigation.calibration.pivot_quality import (
    MAX_PLAUSIBLE_TRANSLATION,
    POS_COLS,
    ROT_COLS,
    PivotResult,
    PoseMoments,
    QualityThresholds,
    Verdict,
    pose_rows,
    rotation_spread,
    system_condition,
    tip_residuals,
)
from navigation.calibration.pose_stack import POSE_ORTHO_TOL, as_pose_stack
from navigation.markers.pose import MarkerPose
from planning.errors import CalibrationError, GeometryError, InputError
from planning.se3 import Array

__all__ = [
    "MAX_PLAUSIBLE_TRANSLATION",
    "METHODS",
    "AlgebraicPivot",
    "PivotMethod",
    "PivotResult",
    "QualityThresholds",
    "RobustPivot",
    "SpherePivot",
    "Verdict",
    "as_pose_stack",
    "calibrate_pivot",
    "fit_sphere",
    "rotation_spread",
    "system_condition",
]


# --- methods -----------------------------------------------------------------------------


class PivotMethod(ABC):
    """A pivot-calibration solver.

    Parameters
    ----------
    min_poses: fewest poses accepted (never below the method's mathematical minimum).
    min_spread: smallest accepted :func:`rotation_spread` [rad] (default 15°).
    max_condition: largest accepted :func:`system_condition` (default 100 ≈ 1.1° RMS rotation
        about the least-excited axis).
    ortho_tol: rigidity tolerance on the input poses (``max|RᵀR − I|``, last row).
    thresholds: verdict rules.
    """

    name: ClassVar[str]
    #: Mathematical minimum number of poses for the method.
    needed: ClassVar[int] = 3

    def __init__(
        self,
        *,
        min_poses: int = 10,
        min_spread: float = math.radians(15.0),
        max_condition: float = 100.0,
        ortho_tol: float = POSE_ORTHO_TOL,
        thresholds: QualityThresholds | None = None,
    ) -> None:
        if not 0 <= min_spread < math.pi:
            raise InputError(field="min_spread", value=min_spread, expected="in [0, π) rad")
        if not max_condition > 1:
            raise InputError(field="max_condition", value=max_condition, expected="> 1")
        self.min_poses = max(int(min_poses), self.needed)
        self.min_spread = float(min_spread)
        self.max_condition = float(max_condition)
        self.ortho_tol = float(ortho_tol)
        self.thresholds = thresholds or QualityThresholds()

    def solve(self, T_cam_marker: ArrayLike | Sequence[MarkerPose]) -> PivotResult:
        """Calibrate from N tracked poses (N, 4, 4) [m] or MarkerPoses.

        Raises :class:`ShapeError`/:class:`TransformError` on malformed poses,
        :class:`UnitsError` on translations that look like mm, :class:`GeometryError` on too
        few poses, too little rotation spread or a rank-deficient system, and
        :class:`CalibrationError` when the robust method finds no consensus.
        """
        X, mom = pose_rows(
            T_cam_marker, min_poses=self.min_poses, method=self.name, ortho_tol=self.ortho_tol
        )
        n = len(X)
        self._check_geometry(mom, "")
        b_tip, b_post, inliers, used = self._fit(X, mom)
        res = tip_residuals(X, b_tip, b_post)
        r_in = res if used is mom else res[inliers]  # used is mom ⇔ all poses are inliers
        rms = math.sqrt(float(r_in @ r_in) / len(r_in))
        return PivotResult(
            self.name, b_tip, b_post, rms, res, used.spread, used.condition, inliers,
            self.thresholds.verdict(rms, used.spread, len(r_in) / n),
        )  # fmt: skip

    def _check_geometry(self, mom: PoseMoments, which: str) -> None:
        if mom.spread < self.min_spread:
            raise GeometryError(
                field=f"rotation spread{which}",
                value=f"{math.degrees(mom.spread):.2f}°",
                expected=f"≥ {math.degrees(self.min_spread):.2f}° (pivot the tool further)",
            )
        if not mom.condition <= self.max_condition:
            raise GeometryError(
                f"rank-deficient: rotations{which} (nearly) share one axis",
                field="pivot system condition",
                value=f"{mom.condition:.3g}",
                expected=f"≤ {self.max_condition:.3g}",
            )

    @abstractmethod
    def _fit(self, X: Array, mom: PoseMoments) -> tuple[Array, Array, Array, PoseMoments]:
        """``(b_tip, b_post, inlier mask, moments of the inliers)`` from pose rows (N, 16)."""


class AlgebraicPivot(PivotMethod):
    """Linear least squares of eq. 3 (pseudo-inverse solution, paper III.B.2.a)."""

    name = "algebraic"

    def _fit(self, X: Array, mom: PoseMoments) -> tuple[Array, Array, Array, PoseMoments]:
        b_tip, b_post = mom.solve()
        return b_tip, b_post, np.ones(len(X), dtype=bool), mom


class SpherePivot(PivotMethod):
    """Geometric sphere fit of the marker origins (Gauss–Newton from the linear Kåsa fit),
    then ``b_tip = mean_k R_kᵀ (b_post − p_k)``."""

    name = "sphere"
    needed = 4

    def _fit(self, X: Array, mom: PoseMoments) -> tuple[Array, Array, Array, PoseMoments]:
        p = X[:, POS_COLS]
        c = fit_sphere(p)[0]
        R = X[:, ROT_COLS].reshape(-1, 3, 3)
        b_tip = np.einsum("kji,kj->i", R, c - p) / len(X)
        return b_tip, c, np.ones(len(X), dtype=bool), mom


def fit_sphere(points: Array, iterations: int = 30) -> tuple[Array, float]:
    """Centre [m] and radius [m] minimising ``Σ (‖p_k − c‖ − r)²``.

    Starts from the algebraic (Kåsa) fit ``‖p‖² = 2 c·p + (r² − ‖c‖²)`` and refines with
    Gauss–Newton (analytic Jacobian, normal equations) until the step is below 1e-12 m.
    """
    mean = points.mean(axis=0)
    q = points - mean  # centred for conditioning
    A = np.c_[2.0 * q, np.ones(len(q))]
    sol = np.linalg.solve(A.T @ A, A.T @ np.einsum("ki,ki->k", q, q))
    c = sol[:3]
    r = math.sqrt(max(sol[3] + c @ c, 0.0))
    J = np.empty_like(A)
    J[:, 3] = -1.0
    for _ in range(iterations):
        d = q - c
        dist = np.sqrt(np.einsum("ki,ki->k", d, d))
        if not dist.all():
            break
        J[:, :3] = -d / dist[:, None]
        step = np.linalg.solve(J.T @ J, J.T @ (r - dist))
        c = c + step[:3]
        r += float(step[3])
        if np.abs(step).max() < 1e-12:
            break
    return c + mean, float(r)


class RobustPivot(PivotMethod):
    """RANSAC over minimal 3-pose algebraic solutions, then iterative re-fitting.

    A pose is an inlier when its residual ``e_k`` ≤ ``threshold`` [m] (default 2 mm).
    Samples are drawn in seeded batches of 64 until the standard RANSAC bound for
    ``confidence`` is met or ``max_iterations`` is reached; the best consensus is refitted
    by least squares and the inlier set re-selected until it stops changing.  Fewer than
    ``min_inlier_fraction`` inliers raise :class:`CalibrationError`; the spread and condition
    checks are repeated on the inliers.
    """

    name = "robust"
    needed = 6

    def __init__(
        self,
        *,
        threshold: float = 2e-3,
        min_inlier_fraction: float = 0.5,
        max_iterations: int = 512,
        confidence: float = 0.999,
        seed: int = 0,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        if not threshold > 0:
            raise InputError(field="threshold", value=threshold, expected="> 0 m")
        if not 0 < min_inlier_fraction <= 1:
            raise InputError(
                field="min_inlier_fraction", value=min_inlier_fraction, expected="in (0, 1]"
            )
        if not 0 < confidence < 1:
            raise InputError(field="confidence", value=confidence, expected="in (0, 1)")
        self.threshold = float(threshold)
        self.min_inlier_fraction = float(min_inlier_fraction)
        self.max_iterations = max(int(max_iterations), 1)
        self.confidence = float(confidence)
        self.seed = seed

    def _consensus(self, X: Array) -> Array:
        """Inlier mask of the best minimal-sample model (RANSAC)."""
        n = len(X)
        R, p = X[:, ROT_COLS].reshape(n, 3, 3), X[:, POS_COLS]
        rng = np.random.default_rng(self.seed)
        best, best_count = np.zeros(n, dtype=bool), 0
        done, wanted, batch = 0, self.max_iterations, 64
        while done < min(wanted, self.max_iterations):
            idx = np.argsort(rng.random((batch, n)), axis=1)[:, :3]
            done += batch
            Rs, ps = R[idx], p[idx]  # (B, 3, 3, 3), (B, 3, 3)
            Rm, pm = Rs.mean(axis=1), ps.mean(axis=1)
            M = np.eye(3) - np.einsum("bji,bjk->bik", Rm, Rm)
            rhs = np.einsum("bji,bj->bi", Rm, pm) - np.einsum("bsji,bsj->bi", Rs, ps) / 3.0
            ok = np.abs(np.linalg.det(M)) > 1e-9
            if not ok.any():
                continue
            b_tip = np.linalg.solve(M[ok], rhs[ok][..., None])[..., 0]
            b_post = np.einsum("bij,bj->bi", Rm[ok], b_tip) + pm[ok]
            tips = np.einsum("kij,bj->bki", R, b_tip) + p[None] - b_post[:, None]
            inl = np.einsum("bki,bki->bk", tips, tips) <= self.threshold**2
            counts = inl.sum(axis=1)
            j = int(np.argmax(counts))
            if counts[j] > best_count:
                best_count, best = int(counts[j]), inl[j]
                miss = 1.0 - (best_count / n) ** 3
                wanted = (
                    0 if miss <= 0 else math.ceil(math.log(1 - self.confidence) / math.log(miss))
                )
        return best

    def _fit(self, X: Array, mom: PoseMoments) -> tuple[Array, Array, Array, PoseMoments]:
        n = len(X)
        inliers = self._consensus(X)
        for _ in range(20):
            if inliers.sum() < self.needed:
                break
            sub = PoseMoments(X[inliers])
            if not sub.condition <= self.max_condition:
                break  # refused below by the geometry check on the inliers
            b_tip, b_post = sub.solve()
            new = tip_residuals(X, b_tip, b_post) <= self.threshold
            if np.array_equal(new, inliers):
                break
            inliers = new
        count = int(inliers.sum())
        if count < max(self.needed, math.ceil(self.min_inlier_fraction * n)):
            raise CalibrationError(
                field="robust pivot consensus",
                value=f"{count} of {n} poses within {self.threshold * 1e3:g} mm",
                expected=f"≥ {self.min_inlier_fraction:.0%} of the poses",
            )
        used = PoseMoments(X[inliers]) if count < n else mom
        self._check_geometry(used, " of the inliers")
        b_tip, b_post = used.solve()
        return b_tip, b_post, inliers, used


METHODS: dict[str, type[PivotMethod]] = {
    cls.name: cls for cls in (AlgebraicPivot, SpherePivot, RobustPivot)
}


def calibrate_pivot(
    T_cam_marker: ArrayLike | Sequence[MarkerPose], method: str = "algebraic", **options: Any
) -> PivotResult:
    """Pivot calibration with the named method (``algebraic``, ``sphere`` or ``robust``)."""
    if method not in METHODS:
        raise InputError(field="method", value=method, expected=" | ".join(METHODS))
    return METHODS[method](**options).solve(T_cam_marker)
