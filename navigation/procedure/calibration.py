"""Tip calibration as the procedure runs it (paper IV steps 6–7, eq. 3): pivoting with
refusal and retry, and the drill axis of the handpiece from a sleeve spin.

* :class:`PivotAttempts` — calibrates each pivot's tracked ok poses with
  :func:`navigation.calibration.pivot.calibrate_pivot` and refuses an attempt whose geometry is
  rejected (too little spread, rank loss, no robust consensus) or whose verdict is *poor*;
  the operator then pivots again, wider.  Every attempt is reported.
* :func:`fit_spin_axis` — a pivot fixes the tip position only; the guidance also needs the
  drill axis.  With the bit in a calibration sleeve and the handpiece spun about it, every
  tracked rotation satisfies ``R_k u = u_cam`` for the axis ``u`` in the marker frame, so
  ``u`` is the right singular vector of ``mean_k R_k`` with the largest singular value
  (the other two singular values are ``mean cos θ_k`` < 1 for a spin of angles θ_k).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from navigation.calibration.pivot import PivotResult, Verdict, calibrate_pivot
from navigation.calibration.tre_shared import pivot_tip_covariance
from planning import se3
from planning.errors import CalibrationError, GeometryError
from planning.se3 import Array


class PivotAttempt(NamedTuple):
    """One pivoting attempt: target spread [rad] (``None`` when unknown), ok poses captured,
    outcome (``refused``, ``poor``, ``marginal``, ``good``), RMS [m] (when calibrated) and
    the refusal reason."""

    spread_target: float | None
    ok_poses: int
    outcome: str
    rms: float | None
    reason: str | None

    def to_dict(self) -> dict[str, Any]:
        target = self.spread_target
        return {
            "spread_target_deg": None if target is None else round(math.degrees(target), 3),
            "ok_poses": self.ok_poses,
            "outcome": self.outcome,
            "rms_mm": None if self.rms is None else self.rms * 1e3,
            "reason": self.reason,
        }


class PivotAttempts:
    """The attempts of one tip calibration: each :meth:`attempt` calibrates one pivot's
    poses; a refused or *poor* one is recorded and ``None`` returned (pivot again, wider);
    the ``max_attempts``-th refusal raises :class:`CalibrationError` naming ``what``."""

    def __init__(
        self,
        what: str,
        method: str = "robust",
        min_spread: float = math.radians(20.0),
        seed: int = 0,
        max_attempts: int = 3,
    ) -> None:
        self.what, self.method, self.max_attempts = what, method, max_attempts
        self.options: dict[str, Any] = {"min_spread": min_spread}
        if method == "robust":
            self.options["seed"] = seed
        self.attempts: list[PivotAttempt] = []
        self.accepted: Array | None = None  #: the poses of the attempt that calibrated

    def attempt(self, poses: Array, spread_target: float | None = None) -> PivotResult | None:
        """Calibrate from the ok poses ``T_cam_marker`` (N, 4, 4) [m] of one pivot."""
        n = len(poses)
        try:
            r = calibrate_pivot(poses, self.method, **self.options)
        except (GeometryError, CalibrationError) as exc:
            self.attempts.append(PivotAttempt(spread_target, n, "refused", None, str(exc)))
        else:
            if r.verdict is not Verdict.POOR:
                self.attempts.append(PivotAttempt(spread_target, n, r.verdict.value, r.rms, None))
                self.accepted = np.asarray(poses, dtype=np.float64)
                return r
            reason = f"poor verdict: RMS {r.rms * 1e3:.3f} mm"
            self.attempts.append(PivotAttempt(spread_target, n, "poor", r.rms, reason))
        if len(self.attempts) >= self.max_attempts:
            raise all_refused(self.what, self.attempts)
        return None


def all_refused(what: str, attempts: Sequence[PivotAttempt]) -> CalibrationError:
    """The error of a tip calibration whose every attempt was refused."""
    last = attempts[-1].reason if attempts else "no attempt"
    return CalibrationError(
        field=f"{what} tip calibration",
        value=f"{len(attempts)} attempts refused (last: {last})",
        expected="a good or marginal pivot calibration",
    )


def pivot_result_dict(
    r: PivotResult, attempts: Sequence[PivotAttempt], poses: Array | None = None
) -> dict[str, Any]:
    """A pivot calibration as a case step result (mm, degrees); :func:`pivot_from_dict`
    reads it back.  With the calibrated attempt's ``poses`` (N, 4, 4) also ``tip_cov_mm2``,
    the tip offset's covariance (3×3, marker frame) from its inlier rotations and RMS
    (:func:`navigation.calibration.tre_shared.pivot_tip_covariance`)."""
    extra: dict[str, Any] = {}
    if poses is not None and len(poses) == r.n_poses and r.n_inliers >= 3:
        R = np.asarray(poses, dtype=np.float64)[np.asarray(r.inliers, dtype=bool), :3, :3]
        extra["tip_cov_mm2"] = (pivot_tip_covariance(R, r.rms) * 1e6).tolist()
    return {
        "tip_mm": [float(x) * 1e3 for x in r.tip_offset],
        "rms_mm": float(r.rms * 1e3),
        "spread_deg": float(math.degrees(r.rotation_spread)),
        "condition": float(r.condition),
        "verdict": r.verdict.value,
        "method": r.method,
        "n_poses": r.n_poses,
        "n_inliers": r.n_inliers,
        "pivot_point_mm": [float(x) * 1e3 for x in r.pivot_point],
        "residuals_mm": [round(float(x) * 1e3, 6) for x in r.residuals],
        "inliers": [bool(x) for x in r.inliers],
        "attempts": [a.to_dict() for a in attempts],
        **extra,
    }


def pivot_from_dict(d: dict[str, Any]) -> PivotResult:
    """The :class:`PivotResult` stored by :func:`pivot_result_dict` (SI units)."""
    res = np.asarray(d.get("residuals_mm", []), dtype=np.float64) * 1e-3
    inl = np.asarray(d.get("inliers", [True] * len(res)), dtype=bool)
    return PivotResult(
        d["method"], np.asarray(d["tip_mm"], float) * 1e-3,
        np.asarray(d["pivot_point_mm"], float) * 1e-3, d["rms_mm"] * 1e-3, res,
        math.radians(d["spread_deg"]), d["condition"], inl, Verdict(d["verdict"]),
    )  # fmt: skip


class SpinAxis(NamedTuple):
    """Drill axis from a sleeve spin: unit ``axis`` (marker frame), ``rms`` [rad] of the
    per-pose axis direction in cam about its mean, rotation ``range`` [rad] about it,
    number of poses."""

    axis: Array
    rms: float
    range: float
    n_poses: int

    def to_dict(self, tip: Array) -> dict[str, Any]:
        """As extra keys of the handpiece calibration result, with ``T_marker_tip_mm``."""
        return {
            "axis": [float(x) for x in self.axis],
            "axis_rms_deg": float(math.degrees(self.rms)),
            "spin_range_deg": float(math.degrees(self.range)),
            "spin_poses": self.n_poses,
            "T_marker_tip_mm": se3.to_mm(se3.frame_from_z(self.axis, tip)).tolist(),
        }


def fit_spin_axis(
    T_cam_marker: Array, tip: Array, min_range: float = math.radians(20.0)
) -> SpinAxis:
    """The common rotation axis of poses spun about one fixed axis (module docstring); the
    sign makes ``u · tip > 0`` (the bit points away from the marker, toward the tip
    ``tip`` [m, marker frame]).  Raises :class:`GeometryError` for fewer than 6 poses or a
    spin range under ``min_range`` [rad]."""
    T = np.asarray(T_cam_marker, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4) or len(T) < 6:
        raise GeometryError(
            field="sleeve spin poses", value=f"{len(T)} poses", expected="at least 6 ok poses"
        )
    R = T[:, :3, :3]
    rel = np.einsum("kji,jl->kil", R, R[0])  # R_kᵀ R_0
    turn = max(se3.rotation_angle(m) for m in rel)
    if turn < min_range:
        raise GeometryError(
            field="sleeve spin range",
            value=f"{math.degrees(turn):.1f}°",
            expected=f"≥ {math.degrees(min_range):.0f}° (spin the handpiece further)",
        )
    _, _, Vt = np.linalg.svd(R.mean(axis=0))
    u = Vt[0] if np.dot(Vt[0], tip) >= 0 else -Vt[0]
    dirs = R @ u
    mean = dirs.mean(axis=0)
    mean /= np.linalg.norm(mean)
    ang = np.arccos(np.clip(dirs @ mean, -1.0, 1.0))
    return SpinAxis(u, float(np.sqrt(np.mean(ang**2))), float(turn), len(T))


__all__ = [
    "PivotAttempt",
    "PivotAttempts",
    "SpinAxis",
    "all_refused",
    "fit_spin_axis",
    "pivot_from_dict",
    "pivot_result_dict",
]
