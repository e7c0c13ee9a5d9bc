"""The registration's predicted target error with the errors all fiducials share.

Fitzpatrick's TRE (:func:`navigation.calibration.registration.predict_tre`, and its anisotropic
form :func:`navigation.guidance.uncertainty.registration_covariance`) assumes that each fiducial's
localisation error is independent of the others'.  An error that moves every digitized fiducial
*together* is not averaged by the fit at all: the registration absorbs it as a rigid motion and
carries it whole to the target.  So the predicted covariance of the target error is a sum,

    Σ_TRE(r) = Σ_Fitzpatrick(r) + Σ_k Σ_k(r),

of independent terms, each the covariance of a rigid error propagated to the target ``r``:

* ``digitizer_tip`` — the digitizer's tip calibration ``b`` (pivot, eq. 3): every fiducial is
  digitized as ``p = R_patient_digitizer · b + …``, the pen held much the same way each time, so
  a tip error ``δb`` moves them all by ``R̄ δb`` (``R̄`` the mean hold): ``R̄ Σ_b R̄ᵀ``, with
  ``Σ_b`` from the pivot fit (:func:`pivot_tip_covariance`);
* ``patient_marker`` — the tracked patient frame's systematic error against the digitizer's
  tip (the markers' LEDs as built against their design, seen from the one view of the
  digitizing, and the stereo calibration's warp of the relative geometry): a rotation
  ``σ_θ`` per axis about the patient marker's LED centroid ``c`` and a translation ``σ_t``
  per axis, so ``σ_t² I + σ_θ² [r − c]× [r − c]×ᵀ`` (:func:`rigid_error_covariance`) — the
  lever is the target's distance from the marker, ~0.1 m at a dental site;
* ``stent_reseat`` — the stent seated at surgery slightly otherwise than at the scan: a
  rotation about the beads' centroid and a translation, the same form with the stated
  repeatability (3-D RMS ``t``, RMS angle ``ρ``: per axis ``t/√3``, ``ρ/√3``).

:func:`radius_95` is the radius that holds the 3-D target error with 95 % probability under a
covariance (the bound a true TRE is tested against).  Units: m, rad.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike

from navigation.guidance.uncertainty import pivot_covariance
from navigation.tracking.pose_covariance import cross_matrix
from planning.errors import InputError
from planning.se3 import Array, as_array

#: The shared terms, in the order reported.
SHARED_TERMS = ("digitizer_tip", "patient_marker", "stent_reseat")

# standard normal draws for the radius quantile: fixed, so the bound is reproducible
_DRAWS = np.random.default_rng(20260).standard_normal((200_000, 3))


def _sigma(value: float, name: str) -> float:
    if not (math.isfinite(value) and value >= 0):
        raise InputError(field=name, value=value, expected="a finite value ≥ 0")
    return float(value)


def rigid_error_covariance(
    target: ArrayLike, centre: ArrayLike, sigma_rotation: float, sigma_translation: float
) -> Array:
    """Covariance (3×3) [m²] at ``target`` [m] of a rigid error with independent per-axis
    rotation ``sigma_rotation`` [rad] about ``centre`` [m] and translation
    ``sigma_translation`` [m]: ``σ_t² I + σ_θ² [r − c]× [r − c]×ᵀ`` (same frame)."""
    r = as_array(target, (3,), "target") - as_array(centre, (3,), "centre")
    s_r = _sigma(sigma_rotation, "sigma_rotation")
    s_t = _sigma(sigma_translation, "sigma_translation")
    X = cross_matrix(r)
    return s_t * s_t * np.eye(3) + s_r * s_r * (X @ X.T)


def pivot_tip_covariance(R_marker: ArrayLike, rms: float) -> Array:
    """Covariance (3×3, marker frame) [m²] of a pivot-calibrated tip offset from the rotations
    ``R_marker`` (N, 3, 3) of the poses it used and its RMS residual ``rms`` [m]: the white
    part (:func:`navigation.guidance.uncertainty.pivot_covariance`, averaged over the poses)
    plus ``rms²/3`` per axis, the floor of a residual that changes smoothly with the view (the
    markers as built, the stereo calibration) and so does not average."""
    return pivot_covariance(R_marker, rms) + (_sigma(rms, "rms") ** 2 / 3.0) * np.eye(3)


def digitizer_tip_covariance(R_patient_digitizer: ArrayLike, cov_tip: ArrayLike) -> Array:
    """The tip calibration's shared term (3×3, patient frame) [m²]: ``R̄ Σ_b R̄ᵀ`` with ``R̄``
    the mean of the digitizer's orientations in the patient frame over the fiducials
    ``R_patient_digitizer`` (n, 3, 3) and ``cov_tip`` (3×3, digitizer frame)."""
    R = np.asarray(R_patient_digitizer, dtype=float)
    if R.ndim != 3 or R.shape[1:] != (3, 3) or len(R) < 1:
        raise InputError(
            field="R_patient_digitizer", value=R.shape, expected="(n ≥ 1, 3, 3) rotations"
        )
    Rm = R.mean(axis=0)
    C = as_array(cov_tip, (3, 3), "cov_tip")
    return Rm @ C @ Rm.T


def radius_95(cov: ArrayLike, level: float = 0.95) -> float:
    """The radius [m] within which a zero-mean Gaussian 3-D error of covariance ``cov``
    (3×3) [m²] lies with probability ``level`` (the quantile of ``‖e‖``, from fixed draws:
    reproducible, within ±0.3 %)."""
    C = as_array(cov, (3, 3), "cov")
    if not 0.0 < level < 1.0:
        raise InputError(field="level", value=level, expected="a probability 0–1")
    lam = np.clip(np.linalg.eigvalsh(0.5 * (C + C.T)), 0.0, None)
    r2 = _DRAWS**2 @ lam
    return float(math.sqrt(np.quantile(r2, level)))


def total_covariance(independent: ArrayLike, shared: Mapping[str, ArrayLike]) -> Array:
    """``independent`` (3×3) plus every shared term (3×3 each, same frame), symmetrised."""
    cov = as_array(independent, (3, 3), "independent").copy()
    for name, c in shared.items():
        cov = cov + as_array(c, (3, 3), f"shared[{name}]")
    return 0.5 * (cov + cov.T)


__all__ = [
    "SHARED_TERMS",
    "digitizer_tip_covariance",
    "pivot_tip_covariance",
    "radius_95",
    "rigid_error_covariance",
    "total_covariance",
]
