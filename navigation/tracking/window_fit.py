"""The tracking mode's fit, gates and refit (:mod:`navigation.tracking.windowed`, step 5):
the identification's SVD fit (:func:`navigation.markers.batch_fit.batch_rigid_fit`, the
same arithmetic, with the model's side — weights, centroids, centred model — computed once
per set of LEDs used, :class:`FitCache`: a frame pays only the measured side), its gates with the prior's motion bound
(:func:`navigation.markers.identify.verify.gate`), then the full path's Gauss–Newton refit
(:func:`navigation.tracking.pose_refine.gauss_newton`), for every tracked marker at once.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from navigation.markers.batch_fit import BatchFit, det_stack, svd_stack
from navigation.markers.identify.config import IdentifyConfig
from navigation.tracking.fit_kernels import fit_kernel, gates_kernel
from navigation.vision import kernels
from planning.se3 import Array


class GateTables(NamedTuple):
    """Per tracked marker (J,) tables the gates read, and the noise model's constants."""

    fragile: np.ndarray  # (J, 2**n) the identification's fragile subsets
    bits: np.ndarray  # (n,) LED bit values
    normals: Array  # (J, 3) in the marker frame (zero: none)
    has_normal: np.ndarray  # (J,)
    any_normal: bool
    s2_coef: tuple[float, float, float]  # σ² = a z⁴ + b z² + c of a point at distance z
    rig_center: Array  # (3,) [m]


class FitCache:
    """The model's side of :func:`fit` per set of LEDs used (``used`` (J, n) as bytes):
    the weights, their sums, the model centroids and the centred, weighted model —
    the same LEDs are used frame after frame, so these are computed once."""

    def __init__(self) -> None:
        self._hit: dict[bytes, tuple[Array, Array, Array, Array, Array]] = {}

    def get(self, model: Array, used: np.ndarray) -> tuple[Array, Array, Array, Array, Array]:
        """``(w (J, n), w (J, 1, n), Σw (J, 1), model centroid (J, 3), wqᵀ (J, 3, n))``."""
        key = used.tobytes()
        got = self._hit.get(key)
        if got is None:
            w = used.astype(np.float64)
            wsum = np.maximum(w.sum(axis=1), 1e-300)[:, None]
            wt = w[:, None, :]
            cm = (wt @ model)[:, 0] / wsum
            wq = (model - cm[:, None, :]) * w[:, :, None]
            if len(self._hit) > 64:
                self._hit.clear()
            got = self._hit[key] = (w, wt, wsum, cm, wq.transpose(0, 2, 1).copy())
        return got


def fit(model: Array, meas: Array, used: np.ndarray, cache: FitCache | None = None) -> BatchFit:
    """SVD fits (J) of ``model`` (J, n, 3) to ``meas`` (J, n, 3) on the ``used`` (J, n) LEDs:
    the arithmetic of :func:`navigation.markers.batch_fit.batch_rigid_fit` (Arun /
    Umeyama, the reflection guard), with the model's side from ``cache`` and the
    cross-covariance as ``Σ wᵢ (mᵢ − m̄) pᵢᵀ`` (the points' centroid drops out of it:
    ``Σ wᵢ (mᵢ − m̄) = 0``).  Residuals are zero on the LEDs not used."""
    if kernels.enabled():
        return BatchFit(*fit_kernel(model, meas, used))
    w, wt, wsum, cm, wqT = (cache or FitCache()).get(model, used)
    cp = (wt @ meas)[:, 0]
    cp /= wsum
    U, sv, Vt = svd_stack(wqT @ meas)
    V = Vt.transpose(0, 2, 1)
    Ut = U.transpose(0, 2, 1)
    R = V @ Ut
    flip = det_stack(R) < 0
    if flip.any():  # a reflection: flip the axis of the smallest singular value
        V = V.copy()
        V[:, :, 2] *= (1.0 - 2.0 * flip)[:, None]
        R = V @ Ut
    t = cp - (R @ cm[:, :, None])[:, :, 0]
    res = meas - model @ R.transpose(0, 2, 1)
    res -= t[:, None, :]
    res *= w[:, :, None]
    r2 = res * res
    rms = np.sqrt(r2.sum(axis=(1, 2)) / wsum[:, 0])
    return BatchFit(R, t, res, rms, sv, cp)


def gates(
    icfg: IdentifyConfig,
    tab: GateTables,
    f: BatchFit,
    meas: Array,
    used: np.ndarray,
    count: np.ndarray,
    T_last: Array,
    age: Array,
) -> tuple[np.ndarray, Array]:
    """(J,) whether each SVD fit ``f`` passes the gates of
    :func:`navigation.markers.identify.verify.gate` with its prior (the motion bound of
    :mod:`navigation.markers.identify.prior` from the last pose ``T_last`` (J, 4, 4),
    ``age`` (J,) [s]: the fewest LEDs ``prior_min_leds``), and (J, n) each LED's χ²
    (its residual over its point's total variance; 0 for the LEDs not used)."""
    if kernels.enabled():
        return gates_kernel(
            _limits(icfg), bool(icfg.reject_fragile), tab.fragile, tab.bits,
            tab.normals, tab.has_normal, tab.any_normal, tab.s2_coef, tab.rig_center,
            f.R, f.t, f.residuals, f.rms, f.sv, f.centroid, meas, used, count, T_last, age,
        )  # fmt: skip
    dtn = f.t - T_last[:, :3, 3]
    dtn *= dtn
    cos = (T_last[:, :3, :3] * f.R).sum(axis=(1, 2))
    cos -= 1.0
    cos *= 0.5
    ok = dtn.sum(axis=1) <= (icfg.prior_translation_m + icfg.prior_speed_m_s * age) ** 2
    ang = np.minimum(icfg.prior_rotation_rad + icfg.prior_angular_speed_rad_s * age, np.pi)
    ok &= cos >= np.cos(ang)
    a, b, c = tab.s2_coef
    z2 = meas - tab.rig_center
    z2 *= z2
    z2 = z2.sum(axis=2)
    r2 = f.residuals * f.residuals
    chi2 = r2.sum(axis=2)
    chi2 *= used
    chi2 /= (z2 * a + b) * z2 + c
    ok &= chi2.sum(axis=1) <= icfg.max_nrms**2 * count
    ok &= chi2.max(axis=1) <= np.where(count <= 3, icfg.max_chi_3**2, icfg.max_chi**2)
    ok &= f.rms <= icfg.rms_abs_max_m
    ok &= f.sv[:, 1] > icfg.collinear_ratio * f.sv[:, 0]
    if icfg.reject_fragile:
        ok &= ~tab.fragile[np.arange(len(count)), used @ tab.bits]
    if tab.any_normal:
        n_cam = (f.R @ tab.normals[:, :, None])[:, :, 0]
        n_cam *= f.centroid
        facing = -n_cam.sum(axis=1)
        limit = icfg.min_facing_cos * np.sqrt((f.centroid * f.centroid).sum(axis=1))
        ok &= ~tab.has_normal | (facing > limit)
    return ok, chi2


def _limits(icfg: IdentifyConfig) -> tuple[float, ...]:
    """The gates' limits of ``icfg`` as :func:`~navigation.tracking.fit_kernels.gates_kernel`
    takes them, built once per configuration (frozen; cached by identity: hashing a
    dataclass per frame costs more than the tuple)."""
    hit = _LIMITS.get(id(icfg))
    if hit is not None and hit[0] is icfg:
        return hit[1]
    lims = (
        icfg.prior_translation_m, icfg.prior_speed_m_s, icfg.prior_rotation_rad,
        icfg.prior_angular_speed_rad_s, icfg.max_nrms, icfg.max_chi_3, icfg.max_chi,
        icfg.rms_abs_max_m, icfg.collinear_ratio, icfg.min_facing_cos,
    )  # fmt: skip
    out = tuple(float(v) for v in lims)
    if len(_LIMITS) > 64:
        _LIMITS.clear()
    _LIMITS[id(icfg)] = (icfg, out)
    return out


_LIMITS: dict[int, tuple[IdentifyConfig, tuple[float, ...]]] = {}


__all__ = ["FitCache", "GateTables", "fit", "gates"]
