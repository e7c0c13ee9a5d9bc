"""First-order covariance of a tracked marker pose, and of a point carried by it.

A marker pose ``T_cam_marker = (R, t)`` fitted to triangulated LEDs ``p_i ≈ R m_i + t`` with
information matrices ``W_i`` (:meth:`navigation.tracking.pose_refine.RayNoise.weights`: the
stereo noise, ≈ 2Z/B times larger along the viewing ray than across it) has, to first order,
the covariance of the maximum-likelihood fit

    Σ_pose = H⁻¹,     H = Σ_i J_iᵀ W_i J_i,     J_i = [−[p_i]×, I]

for a perturbation ``δ = (δθ, δt)`` of the pose on the left, in ``cam``:
``T̂ = (I + [δθ]×, δt) · T``, so that a point ``p`` carried by the marker moves by
``δp = δθ × p + δt = J(p) δ`` (Matei & Meer 1999; for isotropic noise σ this is Arun's fit
with ``Σ_θ = σ² (Σ_i |q_i|² I − q_i q_iᵀ)⁻¹`` about the centroid, the tool-tip error of
West & Maurer 2004).  A point's covariance is ``J(p) Σ_pose J(p)ᵀ`` (:func:`point_covariance`).

:func:`scale_about` applies the variance reduction of a pose filter
(:class:`navigation.tracking.pose_filter.PoseFilter`, which filters a reference point across
and along its ray and the orientation separately) to such a covariance.  Units: m, rad.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from navigation.markers.geometry import MarkerGeometry
from navigation.markers.pose import MarkerPose
from navigation.tracking.pose_filter import VarianceRatio
from navigation.tracking.pose_refine import RayNoise
from planning.errors import GeometryError, InputError, ShapeError
from planning.se3 import Array, as_array


def cross_matrix(p: ArrayLike) -> Array:
    """``[p]×`` (3×3), so that ``[p]× v = p × v``."""
    x, y, z = (float(v) for v in np.asarray(p, dtype=float).reshape(3))
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def point_jacobian(p: ArrayLike) -> Array:
    """``∂p/∂(δθ, δt) = [−[p]×, I]`` (3×6) for a left perturbation in ``p``'s frame."""
    J = np.zeros((3, 6))
    J[:, :3] = -cross_matrix(p)
    J[:, 3:] = np.eye(3)
    return J


def pose_covariance(
    points_cam: ArrayLike, weights: ArrayLike, point_cov: ArrayLike | None = None
) -> Array:
    """Covariance (6×6, ``(δθ [rad], δt [m])``, left perturbation in ``cam``) of a rigid fit
    to the points ``points_cam`` (n, 3) [m] with information matrices ``weights`` (n, 3, 3).

    With ``point_cov`` (n, 3, 3), the points' actual error covariances when they are not
    ``weights⁻¹`` (a fit weighted for one error, seeing another), the sandwich
    ``H⁻¹ (Σ Jᵢᵀ Wᵢ Cᵢ Wᵢ Jᵢ) H⁻¹``: e.g. the part of a pose's error that a manufacturing
    offset of its LEDs causes.

    Raises:
        ShapeError: wrong shapes.
        GeometryError: fewer than three points or collinear points (the pose is not fixed).
    """
    p = np.asarray(points_cam, dtype=float)
    W = np.asarray(weights, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or W.shape != (len(p), 3, 3):
        raise ShapeError(
            field="points_cam/weights",
            value=f"{p.shape} / {W.shape}",
            expected="(n, 3) points and (n, 3, 3) information matrices",
        )
    if len(p) < 3:
        raise GeometryError(field="points_cam", value=len(p), expected="≥ 3 points")
    H = np.zeros((6, 6))
    for pi, Wi in zip(p, W):
        J = point_jacobian(pi)
        H += J.T @ Wi @ J
    cond = np.linalg.cond(H)
    if not np.isfinite(cond) or cond > 1e14:
        raise GeometryError(
            field="points_cam", value=f"condition {cond:.3g}", expected="non-collinear points"
        )
    cov = np.linalg.inv(H)
    if point_cov is not None:
        C = np.asarray(point_cov, dtype=float)
        if C.shape != W.shape:
            raise ShapeError(field="point_cov", value=f"{C.shape}", expected=f"{W.shape}")
        M = np.zeros((6, 6))
        for pi, Wi, Ci in zip(p, W, C):
            J = point_jacobian(pi)
            M += J.T @ Wi @ Ci @ Wi @ J
        cov = cov @ M @ cov
    return 0.5 * (cov + cov.T)


def used_leds_cam(pose: MarkerPose, marker: MarkerGeometry) -> Array:
    """(n, 3) [m, ``cam``]: the LEDs of ``marker`` that the tracked ``pose`` used, placed by
    it (all LEDs when the pose names none)."""
    if not pose.has_pose or pose.T_cam_marker is None:
        raise InputError(field="pose", value=pose.status.value, expected="a pose")
    T = np.asarray(pose.T_cam_marker, dtype=float)
    used = list(pose.leds_used) or list(range(marker.n_leds))
    return marker.leds[used] @ T[:3, :3].T + T[:3, 3]


def marker_pose_covariance(pose: MarkerPose, marker: MarkerGeometry, noise: RayNoise) -> Array:
    """:func:`pose_covariance` of a tracked ``pose`` of ``marker`` from the LEDs it used,
    with the stereo noise model ``noise`` (all LEDs when the pose names none)."""
    leds = used_leds_cam(pose, marker)
    return pose_covariance(leds, noise.weights(leds))


def point_covariance(cov_pose: ArrayLike, p: ArrayLike) -> Array:
    """Covariance (3×3) of the point ``p`` (the pose's parent frame, e.g. a tool tip in
    ``cam``) carried by a pose with covariance ``cov_pose`` (6×6)."""
    C = as_array(cov_pose, (6, 6), "cov_pose")
    J = point_jacobian(as_array(p, (3,), "p"))
    return J @ C @ J.T


def scale_about(
    cov_pose: ArrayLike, center: ArrayLike, ray: ArrayLike, ratio: VarianceRatio
) -> Array:
    """The pose covariance after a filter that reduces the variance of the point ``center``
    by ``ratio.lateral`` across and ``ratio.ray`` along the unit ``ray``, and of the
    orientation by ``ratio.rotation`` (all in the pose's parent frame).

    The covariance is moved to ``center`` (``δc = δt + δθ × c``), scaled by the square roots
    of the ratios (a linear map, so the result stays a covariance and keeps its
    correlations), and moved back.
    """
    C = as_array(cov_pose, (6, 6), "cov_pose")
    c = as_array(center, (3,), "center")
    u = as_array(ray, (3,), "ray")
    n = float(np.linalg.norm(u))
    if not math.isfinite(n) or n < 1e-9:
        raise InputError(field="ray", value=u.tolist(), expected="a non-zero direction")
    u = u / n
    for name, v in zip(ratio._fields, ratio):
        if not (math.isfinite(v) and v >= 0):
            raise InputError(field=f"ratio.{name}", value=v, expected="a finite value ≥ 0")
    # to_c: (δθ, δt) → (δθ, δc)
    to_c = np.eye(6)
    to_c[3:, :3] = -cross_matrix(c)
    Pu = np.outer(u, u)
    S = np.zeros((6, 6))
    S[:3, :3] = math.sqrt(ratio.rotation) * np.eye(3)
    S[3:, 3:] = math.sqrt(ratio.lateral) * (np.eye(3) - Pu) + math.sqrt(ratio.ray) * Pu
    from_c = np.linalg.inv(to_c)
    M = from_c @ S @ to_c
    out = M @ C @ M.T
    return 0.5 * (out + out.T)


__all__ = [
    "cross_matrix",
    "marker_pose_covariance",
    "point_covariance",
    "point_jacobian",
    "pose_covariance",
    "scale_about",
    "used_leds_cam",
]
