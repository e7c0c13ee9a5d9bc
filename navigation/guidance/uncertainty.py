"""The per-frame uncertainty of the drill tip in the plan (``path``) frame: eq. 1 to first order.

Eq. 1, ``T_path_tip = T_path_ct · T_ct_patient · inv(T_cam_patient) · T_cam_tool · T_tool_tip``,
has four uncertain factors, taken as independent:

* the **tool** marker pose (6×6 covariance, :mod:`navigation.tracking.pose_covariance`): the
  tip moves by ``J(p_tip) δ_tool`` in ``cam``;
* the **patient** marker pose: the tip moves by ``−J(p_tip) δ_patient`` relative to it;
* the **tip calibration** ``b_tip`` (3×3 in the tool frame, :func:`pivot_covariance`);
* the **registration** ``T_ct_patient``: the covariance of the target registration error
  at the tip, from the actual fiducial layout (:func:`registration_covariance`, the
  anisotropic form of Fitzpatrick & West 2001 whose trace is
  :func:`navigation.calibration.registration.predict_tre` squared), plus a translation
  shared by all fiducials (e.g. the digitizer's own tip error, which a registration cannot
  average out).

The result (:class:`TipUncertainty`) carries the 3×3 covariance of the tip in ``path``, each
source's share, and the 95 % bounds the display shows: lateral (the 2-D ellipse across the
axis), depth (along it) and the 3-D Mahalanobis test used to calibrate the model
(:meth:`TipUncertainty.contains`).  Units: m, rad.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from navigation.tracking.pose_covariance import cross_matrix, point_covariance
from planning.errors import GeometryError, InputError
from planning.se3 import Array, as_array

#: χ² quantiles at 95 % for 1, 2 and 3 degrees of freedom.
CHI2_95 = {1: 3.841458820694124, 2: 5.991464547107979, 3: 7.814727903251178}

SOURCES = ("tool", "patient", "tip_calibration", "registration")


def registration_covariance(
    fiducials: ArrayLike, target: ArrayLike, fle_rms: float, common: ArrayLike | None = None
) -> Array:
    """Covariance (3×3) of the target registration error at ``target`` [m] for fiducials
    ``fiducials`` (n, 3) [m] (same frame) with independent isotropic localisation error of
    RMS ``fle_rms`` [m] (3-D RMS, σ² = FLE²/3 per axis), plus ``common`` (3×3), a
    translation error shared by every fiducial.

    To first order the fit's rotation error is ``δθ ~ N(0, σ² A⁻¹)`` with
    ``A = Σ (|q_i|² I − q_i q_iᵀ)`` (``q_i`` the centred fiducials) and its translation
    ``N(0, σ²/n I)``, uncorrelated about the centroid, so at ``r = target − centroid``

        Σ_TRE = σ²/n · I + [r]× σ² A⁻¹ [r]×ᵀ  (+ common).

    Raises:
        InputError: a negative or non-finite FLE.
        GeometryError: fewer than three or collinear fiducials.
    """
    P = as_array(fiducials, (None, 3), "fiducials")
    r = as_array(target, (3,), "target")
    if not (math.isfinite(fle_rms) and fle_rms >= 0):
        raise InputError(field="fle", value=fle_rms, expected="a finite RMS FLE ≥ 0 m")
    n = len(P)
    if n < 3:
        raise GeometryError(field="fiducials", value=n, expected="≥ 3 fiducials")
    q = P - P.mean(axis=0)
    A = np.eye(3) * float(np.sum(q * q)) - q.T @ q
    if np.linalg.cond(A) > 1e12:
        raise GeometryError(
            field="fiducials", value="collinear", expected="non-collinear fiducials"
        )
    s2 = fle_rms * fle_rms / 3.0
    X = cross_matrix(r - P.mean(axis=0))
    cov = s2 / n * np.eye(3) + X @ (s2 * np.linalg.inv(A)) @ X.T
    if common is not None:
        cov = cov + as_array(common, (3, 3), "common")
    return 0.5 * (cov + cov.T)


def pivot_covariance(R_marker: ArrayLike, rms: float) -> Array:
    """Covariance (3×3, marker frame) of the pivot-calibrated tip offset ``b_tip`` from the
    marker rotations ``R_marker`` (N, 3, 3) of the poses used and the fit's RMS residual
    ``rms`` [m] (3-D): eq. 3 ``[R_k −I][b_tip; b_post] = −p_k`` by least squares gives
    ``Σ = σ² (MᵀM)⁻¹`` with ``σ² = rms² · N / (3N − 6)`` per residual component."""
    R = np.asarray(R_marker, dtype=float)
    if R.ndim != 3 or R.shape[1:] != (3, 3) or len(R) < 3:
        raise InputError(field="R_marker", value=R.shape, expected="(N ≥ 3, 3, 3) rotations")
    if not (math.isfinite(rms) and rms >= 0):
        raise InputError(field="rms", value=rms, expected="a finite RMS ≥ 0 m")
    N = len(R)
    M = np.zeros((3 * N, 6))
    M[:, :3] = R.reshape(3 * N, 3)
    M[:, 3:] = -np.tile(np.eye(3), (N, 1))
    s2 = rms * rms * N / max(3 * N - 6, 1)
    cov = s2 * np.linalg.pinv(M.T @ M)[:3, :3]
    return 0.5 * (cov + cov.T)


class TipUncertainty(NamedTuple):
    """The tip's uncertainty in ``path`` for one frame.

    cov: total covariance (3×3) [m²] of the tip in ``path`` (z along the planned axis).
    sources: the part of ``cov`` from each source (``SOURCES``).
    """

    cov: Array
    sources: Mapping[str, Array]

    @property
    def lateral_95(self) -> float:
        """Radius [m] that holds the lateral (x, y) error with 95 % probability along the
        ellipse's major axis (√(χ²₂ · λ_max))."""
        lam = float(np.linalg.eigvalsh(self.cov[:2, :2])[-1])
        return math.sqrt(CHI2_95[2] * max(lam, 0.0))

    @property
    def depth_95(self) -> float:
        """± [m] on the depth (z) at 95 % (1.96 σ)."""
        return math.sqrt(CHI2_95[1] * max(float(self.cov[2, 2]), 0.0))

    @property
    def rms(self) -> float:
        """Predicted RMS 3-D error [m] (√trace)."""
        return math.sqrt(max(float(np.trace(self.cov)), 0.0))

    def mahalanobis2(self, error: ArrayLike) -> float:
        """``eᵀ Σ⁻¹ e`` of a 3-D tip error [m] (``path`` frame)."""
        e = as_array(error, (3,), "error")
        return float(e @ np.linalg.solve(self.cov, e))

    def contains(self, error: ArrayLike) -> bool:
        """True when ``error`` lies inside the predicted 95 % ellipsoid."""
        return self.mahalanobis2(error) <= CHI2_95[3]

    def shares(self) -> dict[str, float]:
        """Each source's share of the predicted mean-square error (sums to 1)."""
        total = float(np.trace(self.cov))
        return {
            k: float(np.trace(v)) / total if total > 0 else 0.0 for k, v in self.sources.items()
        }

    def to_dict(self) -> dict[str, float]:
        """Display / file units: mm."""
        return {
            "lateral_95_mm": self.lateral_95 * 1e3,
            "depth_95_mm": self.depth_95 * 1e3,
            "rms_mm": self.rms * 1e3,
        }


def tip_uncertainty(
    T_cam_patient: ArrayLike,
    T_cam_tool: ArrayLike,
    T_tool_tip: ArrayLike,
    T_path_ct: ArrayLike,
    T_ct_patient: ArrayLike,
    *,
    cov_tool: ArrayLike,
    cov_patient: ArrayLike,
    cov_tip: ArrayLike,
    fiducials_ct: ArrayLike,
    fle_rms: float,
    common_ct: ArrayLike | None = None,
) -> TipUncertainty:
    """The tip's covariance in ``path`` from eq. 1's factors (module docstring).

    Args:
        T_cam_patient, T_cam_tool: this frame's marker poses [m].
        T_tool_tip, T_path_ct, T_ct_patient: the calibrated constants of eq. 1 [m].
        cov_tool, cov_patient: the marker poses' covariances (6×6, left perturbation in
            ``cam``), e.g. :func:`navigation.tracking.pose_covariance.marker_pose_covariance`
            scaled by a filter's :func:`~navigation.tracking.pose_covariance.scale_about`.
        cov_tip: covariance (3×3) of the tip offset in the tool frame.
        fiducials_ct: the registration's fiducials in ``ct`` (n, 3) [m].
        fle_rms: their independent localisation error, 3-D RMS [m] (CT and digitization).
        common_ct: covariance (3×3, ``ct``) of an error shared by all fiducials.

    Returns:
        The :class:`TipUncertainty` of this frame.
    """
    Tp = as_array(T_cam_patient, (4, 4), "T_cam_patient")
    Tt = as_array(T_cam_tool, (4, 4), "T_cam_tool")
    Ttt = as_array(T_tool_tip, (4, 4), "T_tool_tip")
    Tpc = as_array(T_path_ct, (4, 4), "T_path_ct")
    Tcp = as_array(T_ct_patient, (4, 4), "T_ct_patient")
    tip_cam = Tt[:3, :3] @ Ttt[:3, 3] + Tt[:3, 3]
    R_ct_cam = Tcp[:3, :3] @ Tp[:3, :3].T
    R_path_cam = Tpc[:3, :3] @ R_ct_cam
    R_cam_tool = Tt[:3, :3]
    tip_ct = R_ct_cam @ (tip_cam - Tp[:3, 3]) + Tcp[:3, 3]
    in_cam = {
        "tool": point_covariance(cov_tool, tip_cam),
        "patient": point_covariance(cov_patient, tip_cam),
        "tip_calibration": R_cam_tool @ as_array(cov_tip, (3, 3), "cov_tip") @ R_cam_tool.T,
    }
    sources = {k: R_path_cam @ v @ R_path_cam.T for k, v in in_cam.items()}
    reg = registration_covariance(fiducials_ct, tip_ct, fle_rms, common_ct)
    sources["registration"] = Tpc[:3, :3] @ reg @ Tpc[:3, :3].T
    cov = sum(sources.values(), np.zeros((3, 3)))
    return TipUncertainty(0.5 * (cov + cov.T), sources)


__all__ = [
    "CHI2_95",
    "SOURCES",
    "TipUncertainty",
    "pivot_covariance",
    "registration_covariance",
    "tip_uncertainty",
]
