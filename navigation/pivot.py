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

Poses come as (N, 4, 4) arrays, MarkerPoses, or from files through
:func:`navigation.pose_stack.load_poses`.  :class:`PivotSimulation` makes seeded noisy
pivoting sessions (LED noise refit by SVD) for tests, examples and benchmarks.
"""

from __future__ import annotations

import enum
import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from navigation.marker_pose import MarkerPose
from navigation.pose_stack import POSE_ORTHO_TOL, as_pose_stack, rows_rigid
from navigation.rigid import rigid_fit
from planning import se3
from planning.errors import CalibrationError, GeometryError, InputError, ShapeError, UnitsError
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


# Pose rows are flat (N, 16): T[i, j] is column 4 i + j.
_R9 = np.array([4 * i + j for i in range(3) for j in range(3)])
_P3 = np.array([3, 7, 11])
_RTP = (  # G[_RTP].sum(1) = mean_k R_kᵀ p_k with G = mean_k x_k x_kᵀ
    np.array([[4 * j + i for j in range(3)] for i in range(3)]),
    np.array([[4 * j + 3 for j in range(3)] for i in range(3)]),
)


def _det3(m: Array) -> float:
    (a, b, c), (d, e, f), (g, h, i) = m.tolist()
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


class _Moments:
    """Means of the pose rows and what eq. 3 derives from them: the Schur complement
    ``M = I − R̄ᵀR̄`` (eigen-decomposed), ``condition``, chordal mean and ``spread``."""

    def __init__(self, X: Array, mean: Array | None = None, G: Array | None = None) -> None:
        n = len(X)
        if mean is None or G is None:
            mean, G = np.full(n, 1.0 / n) @ X, X.T @ X / n
        self.Rm = mean[_R9].reshape(3, 3)
        self.pm = mean[_P3]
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
        w[_R9] = polar.ravel()
        cos = ((X @ w).min() - 1.0) / 2.0
        self.spread = math.acos(min(max(float(cos), -1.0), 1.0))

    def solve(self) -> tuple[Array, Array]:
        """Least-squares ``(b_tip, b_post)`` of eq. 3."""
        b_tip = self.V @ ((self.V.T @ self.rhs) / self.lam)
        return b_tip, self.Rm @ b_tip + self.pm


def _tip_residuals(X: Array, b_tip: Array, b_post: Array) -> Array:
    """``‖R_k b_tip + p_k − b_post‖`` [m] for every row of ``X`` (N, 16)."""
    d = (X.reshape(-1, 4) @ np.append(b_tip, 1.0)).reshape(-1, 4)[:, :3] - b_post
    return np.sqrt(np.einsum("ij,ij->i", d, d))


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
        T = T_cam_marker
        if not (isinstance(T, np.ndarray) and T.dtype == np.float64 and T.ndim == 3):
            T = as_pose_stack(T, tol=self.ortho_tol)
        if T.shape[1:] != (4, 4):
            raise ShapeError(field="T_cam_marker", value=f"shape {T.shape}", expected="(N, 4, 4)")
        n = len(T)
        if n < self.min_poses:
            raise GeometryError(
                field="T_cam_marker",
                value=f"{n} poses",
                expected=f"at least {self.min_poses} poses for {self.name} pivot calibration",
            )
        X = np.ascontiguousarray(T).reshape(n, 16)
        with np.errstate(invalid="ignore", over="ignore"):  # inf/NaN poses: refused below
            mean, G = np.full(n, 1.0 / n) @ X, X.T @ X / n
            rigid = rows_rigid(X, mean, G, self.ortho_tol)
        if not rigid:
            as_pose_stack(T, tol=self.ortho_tol)  # raises on the first bad pose
        mom = _Moments(X, mean, G)
        if mom.rms_translation > MAX_PLAUSIBLE_TRANSLATION:
            raise UnitsError(
                field="T_cam_marker translations",
                value=f"RMS {mom.rms_translation:.4g} m",
                expected=f"metres (≤ {MAX_PLAUSIBLE_TRANSLATION:g} m); were mm given?",
            )
        self._check_geometry(mom, "")
        b_tip, b_post, inliers, used = self._fit(X, mom)
        res = _tip_residuals(X, b_tip, b_post)
        r_in = res if used is mom else res[inliers]  # used is mom ⇔ all poses are inliers
        rms = math.sqrt(float(r_in @ r_in) / len(r_in))
        return PivotResult(
            self.name, b_tip, b_post, rms, res, used.spread, used.condition, inliers,
            self._verdict(rms, used.spread, len(r_in) / n),
        )  # fmt: skip

    def _check_geometry(self, mom: _Moments, which: str) -> None:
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

    def _verdict(self, rms: float, spread: float, inlier_fraction: float) -> Verdict:
        th = self.thresholds
        if rms > th.marginal_rms:
            return Verdict.POOR
        if (
            rms > th.good_rms
            or spread < th.good_spread
            or inlier_fraction < th.good_inlier_fraction
        ):
            return Verdict.MARGINAL
        return Verdict.GOOD

    @abstractmethod
    def _fit(self, X: Array, mom: _Moments) -> tuple[Array, Array, Array, _Moments]:
        """``(b_tip, b_post, inlier mask, moments of the inliers)`` from pose rows (N, 16)."""


class AlgebraicPivot(PivotMethod):
    """Linear least squares of eq. 3 (pseudo-inverse solution, paper III.B.2.a)."""

    name = "algebraic"

    def _fit(self, X: Array, mom: _Moments) -> tuple[Array, Array, Array, _Moments]:
        b_tip, b_post = mom.solve()
        return b_tip, b_post, np.ones(len(X), dtype=bool), mom


class SpherePivot(PivotMethod):
    """Geometric sphere fit of the marker origins (Gauss–Newton from the linear Kåsa fit),
    then ``b_tip = mean_k R_kᵀ (b_post − p_k)``."""

    name = "sphere"
    needed = 4

    def _fit(self, X: Array, mom: _Moments) -> tuple[Array, Array, Array, _Moments]:
        p = X[:, _P3]
        c = fit_sphere(p)[0]
        R = X[:, _R9].reshape(-1, 3, 3)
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
        R, p = X[:, _R9].reshape(n, 3, 3), X[:, _P3]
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

    def _fit(self, X: Array, mom: _Moments) -> tuple[Array, Array, Array, _Moments]:
        n = len(X)
        inliers = self._consensus(X)
        for _ in range(20):
            if inliers.sum() < self.needed:
                break
            sub = _Moments(X[inliers])
            if not sub.condition <= self.max_condition:
                break  # refused below by the geometry check on the inliers
            b_tip, b_post = sub.solve()
            new = _tip_residuals(X, b_tip, b_post) <= self.threshold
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
        used = _Moments(X[inliers]) if count < n else mom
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


# --- simulation --------------------------------------------------------------------------

#: A 5-LED planar T (20 mm grid) in its marker frame [m], for simulations.
T_PATTERN = np.array([[-0.02, 0, 0], [0, 0, 0], [0.02, 0, 0], [0, -0.02, 0], [0, -0.04, 0]])


@dataclass(frozen=True)
class PivotSimulation:
    """A seeded pivoting session: the marker tilted within ``max_tilt`` [rad] about a divot.

    LED positions are perturbed by Gaussian noise with per-axis std ``led_noise`` [m] in
    ``cam`` (default 0.06 mm lateral, 0.26 mm depth: 0.1 px centroid noise at 0.5 m with a
    120 mm baseline) and the pose re-fitted with :func:`navigation.rigid.rigid_fit`.
    """

    tip_offset: Array = field(default_factory=lambda: np.array([0.005, -0.11, -0.015]))
    pivot_point: Array = field(default_factory=lambda: np.array([0.02, 0.01, 0.5]))
    max_tilt: float = math.radians(30.0)
    led_noise: tuple[float, float, float] = (0.06e-3, 0.06e-3, 0.26e-3)
    leds: Array = field(default_factory=lambda: T_PATTERN.copy())

    def poses(self, n: int, rng: np.random.Generator) -> Array:
        """``n`` noisy tracked poses ``T_cam_marker`` (n, 4, 4) [m]."""
        # neutral: marker facing the camera (marker z toward −cam z), tool pointing down
        R0 = np.diag([1.0, -1.0, -1.0])
        axes = rng.normal(size=(n, 3))
        axes /= np.linalg.norm(axes, axis=1, keepdims=True)
        angles = self.max_tilt * np.sqrt(rng.uniform(0, 1, n))
        out = np.empty((n, 4, 4))
        for k in range(n):
            R = se3.from_rotvec(axes[k] * angles[k])[:3, :3] @ R0
            t = self.pivot_point - R @ self.tip_offset
            leds = self.leds @ R.T + t + rng.normal(size=self.leds.shape) * self.led_noise
            out[k] = rigid_fit(leds, self.leds).T_a_b
        return out
