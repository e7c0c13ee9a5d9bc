"""Marker pose refinement with the stereo camera's anisotropic noise (weighted rigid fit).

A triangulated LED is known far better across the viewing ray than along it: with centroid
noise ``σ`` [px], focal length ``f`` [px] and baseline ``B`` [m], a point at depth ``Z`` has
(DESIGN.md's depth formula, both images averaged)

    σ_lateral ≈ Z σ / (f √2) ,        σ_ray ≈ √2 Z² σ / (f B)

— at 0.65 m, 0.06 mm vs 0.5 mm.  The tracker's SVD pose (Arun / Umeyama) weights every axis
alike, so the depth noise leaks into the marker's rotation (≈ 1–2° per frame for a 5-LED
20 mm marker).  :func:`refine_pose` re-fits the pose by Gauss–Newton on the Mahalanobis
distance ``Σ_i (p_i − T m_i)ᵀ W_i (p_i − T m_i)``, ``W_i = (I − r rᵀ)/σ_lat² + r rᵀ/σ_ray²``
(``r`` the unit ray from the baseline's midpoint), the maximum-likelihood pose under that
noise model to first order (cf. Matei & Meer 1999, heteroscedastic registration).  A marker
seen at a slant gains the most (its tilt shows up as lateral foreshortening, measured well).

:func:`refine_tracking` applies it to every marker with a pose in a
:class:`~navigation.tracker.TrackingResult`.  Units: m, px.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from navigation.camera import StereoRig
from navigation.marker_pose import MarkerPose
from navigation.markers import MarkerGeometry
from navigation.tracker import TrackingResult
from planning.se3 import Array
from robot.pose_filter import exp3


def point_weights(points: Array, rig: StereoRig, sigma_px: float) -> Array:
    """Information matrices ``W_i`` (n, 3, 3) [1/m²] of triangulated points (module docstring)."""
    f = float(rig.left.fx)
    B = float(rig.baseline)
    mid = 0.5 * np.asarray(rig.right_center, dtype=float)
    d = points - mid
    rng_ = np.linalg.norm(d, axis=1)
    r = d / rng_[:, None]
    Z = np.maximum(points[:, 2], 1e-3)
    s_lat = Z * sigma_px / (f * math.sqrt(2.0))
    s_ray = math.sqrt(2.0) * Z * Z * sigma_px / (f * B)
    rr = r[:, :, None] * r[:, None, :]
    eye = np.eye(3)[None]
    return (eye - rr) / (s_lat**2)[:, None, None] + rr / (s_ray**2)[:, None, None]


class RayNoise:
    """The measurement noise of a point that averages ``n_points`` triangulated LEDs (e.g. a
    marker's LED centroid): ``(ray, (σ_lateral, σ_ray))`` at a position in ``cam``."""

    def __init__(self, rig: StereoRig, sigma_px: float, n_points: int = 1) -> None:
        self.f = float(rig.left.fx)
        self.B = float(rig.baseline)
        self.mid = 0.5 * np.asarray(rig.right_center, dtype=float)
        self.sigma = float(sigma_px) / math.sqrt(max(1, int(n_points)))

    def __call__(self, p_cam: Array) -> tuple[Array, tuple[float, float]]:
        d = np.asarray(p_cam, dtype=float) - self.mid
        ray = d / float(np.linalg.norm(d))
        Z = max(float(p_cam[2]), 1e-3)
        s_lat = Z * self.sigma / (self.f * math.sqrt(2.0))
        s_ray = math.sqrt(2.0) * Z * Z * self.sigma / (self.f * self.B)
        return ray, (s_lat, s_ray)


def refine_pose(
    T0: Array,
    model_points: Array,
    measured: Array,
    weights: Array,
    iterations: int = 3,
) -> Array:
    """Gauss–Newton on the weighted fit (module docstring) from ``T0`` (4×4).  ``model_points``
    (n, 3) in the marker frame, ``measured`` (n, 3) in ``cam``, ``weights`` (n, 3, 3)."""
    R = T0[:3, :3].copy()
    t = T0[:3, 3].copy()
    n = len(model_points)
    J = np.zeros((n, 3, 6))
    J[:, :, 3:] = np.eye(3)
    for _ in range(iterations):
        q = model_points @ R.T  # R m_i
        res = measured - (q + t)
        # d(R m + t) = −[q]× ω + δt  →  J_i = [−[q_i]×, I]
        J[:, 0, 1], J[:, 0, 2] = q[:, 2], -q[:, 1]
        J[:, 1, 0], J[:, 1, 2] = -q[:, 2], q[:, 0]
        J[:, 2, 0], J[:, 2, 1] = q[:, 1], -q[:, 0]
        JW = np.einsum("nki,nkl->nil", J, weights)  # Jᵢᵀ Wᵢ  (n, 6, 3)
        H = np.einsum("nil,nlj->ij", JW, J)
        g = np.einsum("nil,nl->i", JW, res)
        try:
            delta = np.linalg.solve(H, g)
        except np.linalg.LinAlgError:
            break
        R = exp3(delta[:3]) @ R
        t = t + delta[3:]
        if float(delta @ delta) < 1e-18:
            break
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def refine_tracking(
    result: TrackingResult,
    markers: Sequence[MarkerGeometry],
    rig: StereoRig,
    sigma_px: float,
) -> dict[str, MarkerPose]:
    """Every marker pose of ``result`` re-fitted with :func:`refine_pose` (others unchanged)."""
    out = dict(result.markers)
    if result.point_index is None:
        return out
    pts = result.points.points
    geoms = {m.name: m for m in markers}
    for name, mp in result.markers.items():
        idx = result.point_index.get(name, ())
        geom = geoms.get(name)
        if not mp.has_pose or geom is None or len(idx) < 3:
            continue
        meas = pts[np.asarray(idx, dtype=int)]
        model = geom.leds[np.asarray(mp.leds_used, dtype=int)]
        W = point_weights(meas, rig, sigma_px)
        T = refine_pose(mp.T_cam_marker, model, meas, W)
        rms = float(np.sqrt(np.mean(np.sum((meas - (model @ T[:3, :3].T + T[:3, 3])) ** 2, 1))))
        out[name] = MarkerPose(name, mp.status, T, rms, mp.leds_used, mp.timestamp)
    return out


__all__ = ["RayNoise", "point_weights", "refine_pose", "refine_tracking"]
