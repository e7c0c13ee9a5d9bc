"""A marker's LED geometry as built, characterised from its own tracked points.

A tracker that trusts a marker's nominal design fits every pose against LEDs that are
really a few hundredths of a millimetre elsewhere: the fit absorbs the offsets into a pose
error that changes with the view (a planar 20 mm pattern tilts by tenths of a degree), and
that bias spoils every calibration made with the marker.  Real systems characterise each
tool instead (a per-tool definition file measured by the maker, or a self-calibration from
tracked data).  :func:`characterise` is that step, from the tracker's own data only: many
frames of one marker's triangulated LEDs (identified, in the design's LED order, in the
camera frame) seen in several orientations.

Generalised Procrustes analysis (Gower 1975; with anisotropic point weights as in
Matei & Meer 1999): starting from the design,

1. each frame is aligned to the current template — the SVD fit
   (:func:`navigation.markers.batch_fit.batch_rigid_fit`), then, with ``weights`` (the
   triangulation's information matrices, :meth:`navigation.tracking.pose_refine.RayNoise
   .weights`: depth is ~8× noisier than the lateral directions at 0.6 m), Gauss–Newton on
   the Mahalanobis distance (:func:`navigation.tracking.pose_refine.refine_poses`);
2. each LED is averaged in the marker frame, weighted by its information matrices turned
   into the marker frame, ``m_i = (Σ_k R_kᵀ W_ik R_k)⁻¹ Σ_k R_kᵀ W_ik (p_ik − t_k)``;
3. the mean is re-expressed in the design's frame — the rigid fit of the mean onto the
   design, so the design's origin and axes are kept (six degrees of freedom no data fix);

until no LED moves by more than ``tolerance``.  Views matter: in one orientation the
depth noise falls on one marker axis and is never averaged across, so the frames' rotation
spread must reach ``min_spread``.

The result (:class:`Characterisation`) gives the characterised :class:`MarkerGeometry`,
the per-LED residual RMS, the change from the design and the predicted per-LED standard
error: ``(Σ_k R_kᵀ W_ik R_k)⁻¹`` scaled by the fit's reduced χ² (with weights), or the
residuals' scatter over the frames (without).  Units: m, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from navigation.markers.batch_fit import batch_rigid_fit
from navigation.markers.geometry import MarkerGeometry
from navigation.markers.rigid import rigid_fit
from navigation.tracking.pose_refine import refine_poses
from planning.errors import CalibrationError, GeometryError, InputError, ShapeError
from planning.se3 import Array


@dataclass(frozen=True)
class CharacteriseConfig:
    """How much data a characterisation needs and when it has converged.

    min_frames: fewest frames accepted (20: the per-LED standard error falls as 1/√frames,
        and below ~20 the χ² scaling of the predicted error is itself unreliable).
    min_spread: smallest accepted rotation spread of the frames [rad] (largest angle from
        their chordal mean; 10°: below it the depth noise stays on one marker axis).
    max_iterations: alternations of alignment and averaging before giving up (200: a
        characterisation of 144 frames converges to 1 nm within ~100 in the campaigns' worlds;
        50 once left a patient marker 2 nm short and refused the world).
    tolerance: convergence — the largest LED move of an iteration [m] (1 nm).
    refine_iterations: Gauss–Newton steps of each weighted alignment.
    """

    min_frames: int = 20
    min_spread: float = math.radians(10.0)
    max_iterations: int = 200
    tolerance: float = 1e-9
    refine_iterations: int = 3

    def __post_init__(self) -> None:
        for name, lo in (("min_frames", 3), ("max_iterations", 1), ("refine_iterations", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise InputError(
                    field=f"CharacteriseConfig.{name}", value=v, expected=f"an integer ≥ {lo}"
                )
        if not (math.isfinite(self.min_spread) and 0.0 <= self.min_spread < math.pi):
            raise InputError(
                field="CharacteriseConfig.min_spread", value=self.min_spread,
                expected="0–π rad",
            )  # fmt: skip
        if not (math.isfinite(self.tolerance) and self.tolerance > 0):
            raise InputError(
                field="CharacteriseConfig.tolerance", value=self.tolerance, expected="> 0 m"
            )


@dataclass(frozen=True)
class Characterisation:
    """One marker characterised (module docstring).  [m], [rad].

    geometry: the characterised marker (the design's name and normal, LEDs as built, in
        the design's frame).
    design: the design it started from.
    residual_rms: (N,) per-LED RMS distance of the frames' points from the characterised
        LED, after alignment [m].
    standard_error: (N,) predicted 3-D standard error of each characterised LED [m].
    covariance: (N, 3, 3) each characterised LED's covariance in the marker frame [m²].
    frames: frames used.
    rotation_spread: the frames' rotation spread [rad].
    iterations: alternations until convergence.
    reduced_chi2: the weighted fit's χ² per degree of freedom (≈ 1 when the weights are
        the points' true noise; NaN without weights).
    """

    geometry: MarkerGeometry
    design: MarkerGeometry
    residual_rms: Array
    standard_error: Array
    covariance: Array
    frames: int
    rotation_spread: float
    iterations: int
    reduced_chi2: float

    @property
    def change(self) -> Array:
        """(N, 3) each LED's characterised position minus its design [m]."""
        return self.geometry.leds - self.design.leds

    @property
    def tolerance(self) -> float:
        """The characterised LEDs' remaining per-axis σ [m], RMS over LEDs and axes — what
        replaces the maker's LED tolerance in a noise model once the marker is
        characterised."""
        return float(math.sqrt(np.mean(np.trace(self.covariance, axis1=1, axis2=2)) / 3.0))

    def to_dict(self) -> dict[str, Any]:
        """Figures in file units (mm, degrees)."""
        return {
            "marker": self.geometry.name,
            "frames": self.frames,
            "iterations": self.iterations,
            "rotation_spread_deg": math.degrees(self.rotation_spread),
            "change_mm": np.round(self.change * 1e3, 6).tolist(),
            "change_rms_mm": float(np.sqrt(np.mean(np.sum(self.change**2, axis=1))) * 1e3),
            "residual_rms_mm": np.round(self.residual_rms * 1e3, 6).tolist(),
            "standard_error_mm": np.round(self.standard_error * 1e3, 6).tolist(),
            "tolerance_mm": self.tolerance * 1e3,
            "reduced_chi2": self.reduced_chi2,
        }


def _spread(R: Array) -> float:
    """Largest angle [rad] between one of the rotations ``R`` (F, 3, 3) and their chordal
    mean (the pivot's spread, :func:`navigation.calibration.pivot_quality.rotation_spread`)."""
    U, _, Vt = np.linalg.svd(R.sum(axis=0))
    mean = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    cos = (np.einsum("ij,kij->k", mean, R) - 1.0) / 2.0
    return float(np.arccos(np.clip(cos.min(), -1.0, 1.0)))


def _checked(
    design: MarkerGeometry, points: ArrayLike, weights: ArrayLike | None, cfg: CharacteriseConfig
) -> tuple[Array, Array | None]:
    if not isinstance(design, MarkerGeometry):
        raise InputError(field="design", value=type(design).__name__, expected="a MarkerGeometry")
    P = np.asarray(points, dtype=float)
    n = design.n_leds
    if P.ndim != 3 or P.shape[2] != 3:
        raise ShapeError(
            field="points", value=f"shape {P.shape}", expected=f"(frames, {n}, 3) LED points"
        )
    if P.shape[1] != n:
        raise ShapeError(
            field="points", value=f"{P.shape[1]} LEDs per frame",
            expected=f"the {n} LEDs of marker {design.name!r}",
        )  # fmt: skip
    if len(P) < cfg.min_frames:
        raise CalibrationError(
            field="characterisation frames", value=len(P), expected=f"≥ {cfg.min_frames} frames"
        )
    if not np.all(np.isfinite(P)):
        raise InputError(field="points", value="non-finite entries", expected="finite points [m]")
    if weights is None:
        return P, None
    W = np.asarray(weights, dtype=float)
    if W.shape != (*P.shape, 3):
        raise ShapeError(
            field="weights", value=f"shape {W.shape}",
            expected=f"{(*P.shape, 3)} information matrices, one per point",
        )  # fmt: skip
    sym = np.allclose(W, W.transpose(0, 1, 3, 2), rtol=1e-9, atol=0.0)
    if not (np.all(np.isfinite(W)) and sym and np.all(np.linalg.eigvalsh(W) > 0)):
        raise InputError(
            field="weights", value="a non-finite, asymmetric or non-positive matrix",
            expected="symmetric positive-definite information matrices [1/m²]",
        )  # fmt: skip
    return P, W


def _align(template: Array, P: Array, W: Array | None, iterations: int) -> Array:
    """The poses (F, 4, 4) of ``template`` (N, 3) fitted to each frame of ``P`` (F, N, 3)."""
    F = len(P)
    model = np.broadcast_to(template, P.shape)
    fit = batch_rigid_fit(model, P)
    T = np.tile(np.eye(4), (F, 1, 1))
    T[:, :3, :3] = fit.R
    T[:, :3, 3] = fit.t
    if W is not None:
        T = refine_poses(T, np.ascontiguousarray(model), P, W, iterations)
    return T


def characterise(
    design: MarkerGeometry,
    points: ArrayLike,
    weights: ArrayLike | None = None,
    config: CharacteriseConfig | None = None,
) -> Characterisation:
    """The as-built geometry of ``design`` from ``points`` (F, N, 3) [m, cam]: F frames of
    its N triangulated LEDs in the design's LED order, in several orientations;
    ``weights`` (F, N, 3, 3) [1/m²] their information matrices (None: equal, isotropic).
    Generalised Procrustes analysis in the design's frame (module docstring).

    Raises:
        ShapeError: ``points`` not (F, N, 3) with the design's N LEDs, or ``weights`` not
            one (3, 3) matrix per point.
        InputError: non-finite points, weights not symmetric positive-definite.
        CalibrationError: fewer than ``min_frames`` frames, or no convergence.
        GeometryError: the frames' rotation spread below ``min_spread`` (too few views).
    """
    cfg = config or CharacteriseConfig()
    P, W = _checked(design, points, weights, cfg)
    F, N = P.shape[:2]
    template = np.array(design.leds, dtype=float)
    spread = _spread(_align(template, P, None, 1)[:, :3, :3])
    if spread < cfg.min_spread:
        raise GeometryError(
            field="characterisation rotation spread", value=f"{math.degrees(spread):.2f}°",
            expected=f"≥ {math.degrees(cfg.min_spread):.1f}° (show the marker in several "
            "orientations)",
        )  # fmt: skip
    iterations = 0
    for _ in range(cfg.max_iterations):
        iterations += 1
        T = _align(template, P, W, cfg.refine_iterations)
        R, t = T[:, :3, :3], T[:, :3, 3]
        q = np.einsum("fji,fnj->fni", R, P - t[:, None, :])  # R_kᵀ (p_ik − t_k)
        if W is None:
            mean = q.mean(axis=0)
        else:
            Wm = np.einsum("fji,fnjk,fkl->fnil", R, W, R)  # R_kᵀ W_ik R_k
            info = Wm.sum(axis=0)
            mean = np.linalg.solve(info, np.einsum("fnij,fnj->ni", Wm, q)[..., None])[..., 0]
        gauge = rigid_fit(design.leds, mean).T_a_b  # the mean onto the design
        new = mean @ gauge[:3, :3].T + gauge[:3, 3]
        moved = float(np.max(np.linalg.norm(new - template, axis=1)))
        template = new
        if moved <= cfg.tolerance:
            break
    else:
        raise CalibrationError(
            field="characterisation of marker " + repr(design.name),
            value=f"LEDs still moving by {moved:.3g} m after {cfg.max_iterations} iterations",
            expected=f"convergence to {cfg.tolerance:.3g} m",
        )  # fmt: skip
    T = _align(template, P, W, cfg.refine_iterations)
    R, t = T[:, :3, :3], T[:, :3, 3]
    r = np.einsum("fji,fnj->fni", R, P - t[:, None, :]) - template  # marker-frame residuals
    residual_rms = np.sqrt(np.mean(np.sum(r * r, axis=2), axis=0))
    dof = 3 * N * F - 6 * F - (3 * N - 6)
    if W is None:
        chi2 = math.nan
        cov = np.einsum("fni,fnj->nij", r, r) / F**2 * (3 * N * F / dof)
    else:
        Wm = np.einsum("fji,fnjk,fkl->fnil", R, W, R)
        chi2 = float(np.einsum("fni,fnij,fnj->", r, Wm, r)) / dof
        cov = np.linalg.inv(Wm.sum(axis=0)) * chi2
    geometry = replace(design, leds=template)
    return Characterisation(
        geometry=geometry,
        design=design,
        residual_rms=residual_rms,
        standard_error=np.sqrt(np.trace(cov, axis1=1, axis2=2)),
        covariance=cov,
        frames=F,
        rotation_spread=spread,
        iterations=iterations,
        reduced_chi2=chi2,
    )


__all__ = ["Characterisation", "CharacteriseConfig", "characterise"]
