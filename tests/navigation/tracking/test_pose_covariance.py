"""Pose covariance: known answers (Arun's isotropic case) and Monte Carlo of the weighted fit."""

import numpy as np
import pytest

from navigation.markers.geometry import default_marker
from navigation.markers.pose import MarkerPose, MarkerStatus
from navigation.tracking.pose_covariance import (
    cross_matrix,
    marker_pose_covariance,
    point_covariance,
    point_jacobian,
    pose_covariance,
    scale_about,
    used_leds_cam,
)
from navigation.tracking.pose_filter import VarianceRatio
from navigation.tracking.pose_refine import RayNoise, refine_pose
from navigation.vision.camera import bumblebee2
from planning import se3
from planning.errors import GeometryError, InputError, ShapeError


def _marker_in_cam(seed=0):
    rng = np.random.default_rng(seed)
    m = default_marker("T")
    T = se3.make_transform(se3.from_rotvec(rng.normal(size=3) * 0.3)[:3, :3], (0.02, -0.01, 0.6))
    return m, T, m.leds @ T[:3, :3].T + T[:3, 3]


def test_cross_matrix_and_jacobian_by_finite_differences():
    rng = np.random.default_rng(1)
    p, v = rng.normal(size=3), rng.normal(size=3)
    assert np.allclose(cross_matrix(p) @ v, np.cross(p, v), atol=1e-15)
    d = rng.normal(size=6) * 1e-7
    moved = se3.from_rotvec(d[:3])[:3, :3] @ p + d[3:]
    assert np.allclose(moved - p, point_jacobian(p) @ d, atol=1e-13)


def test_isotropic_fit_is_aruns_closed_form():
    """σ² A⁻¹ for the rotation about the centroid, σ²/n for the centroid (West & Maurer)."""
    _, _, p = _marker_in_cam()
    s = 1e-4
    W = np.repeat(np.eye(3)[None] / s**2, len(p), axis=0)
    C = pose_covariance(p, W)
    c = p.mean(axis=0)
    q = p - c
    A = np.eye(3) * np.sum(q * q) - q.T @ q
    assert np.allclose(C[:3, :3], s**2 * np.linalg.inv(A), rtol=1e-9)
    assert np.allclose(point_covariance(C, c), s**2 / len(p) * np.eye(3), rtol=1e-9, atol=1e-20)


def test_weighted_fit_monte_carlo_matches_the_prediction():
    """Anisotropic stereo noise, Gauss–Newton refit: the predicted covariance of a tool tip
    150 mm from the marker matches 2000 noisy fits to within sampling error (~6 %)."""
    m, T, p = _marker_in_cam(2)
    noise = RayNoise(bumblebee2(), 0.1)
    W = noise.weights(p)
    tip_marker = np.array([0.0, -0.15, 0.02])
    tip = T[:3, :3] @ tip_marker + T[:3, 3]
    pred = point_covariance(pose_covariance(p, W), tip)
    rng = np.random.default_rng(3)
    L = np.linalg.cholesky(np.linalg.inv(W))
    tips = []
    for _ in range(2000):
        meas = p + np.einsum("nij,nj->ni", L, rng.normal(size=p.shape))
        Tf = refine_pose(T, m.leds, meas, W, iterations=3)
        tips.append(Tf[:3, :3] @ tip_marker + Tf[:3, 3])
    emp = np.cov(np.asarray(tips).T)
    assert np.trace(emp) == pytest.approx(np.trace(pred), rel=0.08)
    lam_e, lam_p = np.linalg.eigvalsh(emp)[-1], np.linalg.eigvalsh(pred)[-1]
    assert lam_e == pytest.approx(lam_p, rel=0.1)


def test_marker_pose_covariance_uses_the_leds_of_the_pose():
    m, T, _ = _marker_in_cam(4)
    noise = RayNoise(bumblebee2(), 0.1)
    full = marker_pose_covariance(
        MarkerPose("T", MarkerStatus.OK, T, 0.0, (0, 1, 2, 3, 4)), m, noise
    )
    part = marker_pose_covariance(
        MarkerPose("T", MarkerStatus.PARTIAL, T, 0.0, (0, 1, 3)), m, noise
    )
    assert np.trace(part[:3, :3]) > np.trace(full[:3, :3])
    with pytest.raises(InputError, match="pose"):
        marker_pose_covariance(MarkerPose.missing("T"), m, noise)


def test_used_leds_cam_places_the_leds_the_pose_used():
    m, T, _ = _marker_in_cam(4)
    part = used_leds_cam(MarkerPose("T", MarkerStatus.PARTIAL, T, 0.0, (0, 1, 3)), m)
    np.testing.assert_allclose(part, se3.apply(T, m.leds[[0, 1, 3]]), rtol=0, atol=1e-15)
    none_named = used_leds_cam(MarkerPose("T", MarkerStatus.OK, T, 0.0, ()), m)
    assert none_named.shape == (m.n_leds, 3)
    with pytest.raises(InputError, match="pose"):
        used_leds_cam(MarkerPose.missing("T"), m)


def test_scale_about_known_cases():
    _, _, p = _marker_in_cam(5)
    C = pose_covariance(p, np.repeat(np.eye(3)[None] * 1e8, len(p), axis=0))
    c, ray = p.mean(axis=0), np.array([0.0, 0.0, 1.0])
    assert np.allclose(scale_about(C, c, ray, VarianceRatio(1, 1, 1)), C, rtol=1e-9, atol=1e-22)
    zero = scale_about(C, c, ray, VarianceRatio(0, 0, 0))
    assert np.allclose(zero, 0, atol=1e-22)
    # translation-only reduction: the centre's covariance scales, the rotation's does not
    half = scale_about(C, c, ray, VarianceRatio(0.25, 0.25, 1.0))
    assert np.allclose(half[:3, :3], C[:3, :3], rtol=1e-9)
    assert np.allclose(point_covariance(half, c), 0.25 * point_covariance(C, c), rtol=1e-6)


def test_bad_inputs_raise():
    with pytest.raises(ShapeError, match="points_cam"):
        pose_covariance(np.zeros((3, 2)), np.zeros((3, 3, 3)))
    with pytest.raises(GeometryError, match="≥ 3 points"):
        pose_covariance(np.zeros((2, 3)), np.zeros((2, 3, 3)))
    line = np.array([[0, 0, 0.5], [0.01, 0, 0.5], [0.02, 0, 0.5]])
    with pytest.raises(GeometryError, match="non-collinear"):
        pose_covariance(line, np.repeat(np.eye(3)[None] * 1e8, 3, axis=0))
    with pytest.raises(InputError, match="ray"):
        scale_about(np.eye(6), np.zeros(3), np.zeros(3), VarianceRatio(1, 1, 1))
    with pytest.raises(InputError, match=r"ratio\.ray"):
        scale_about(np.eye(6), np.zeros(3), np.ones(3), VarianceRatio(1, -1, 1))


def test_the_sandwich_with_the_fits_own_weights_is_the_plain_covariance():
    """A fit that weighs by the true covariances: H⁻¹ (Σ JᵀWCWJ) H⁻¹ = H⁻¹; with a larger
    true error the sandwich grows, and a zero error gives zero."""
    _, _, p = _marker_in_cam(6)
    W = RayNoise(bumblebee2(), 0.1).weights(p)
    C = np.linalg.inv(W)
    H_inv = pose_covariance(p, W)
    assert np.allclose(pose_covariance(p, W, C), H_inv, rtol=1e-8, atol=1e-22)
    assert np.allclose(pose_covariance(p, W, 4 * C), 4 * H_inv, rtol=1e-8, atol=1e-22)
    assert np.allclose(pose_covariance(p, W, 0 * C), 0, atol=1e-30)
    with pytest.raises(ShapeError, match="point_cov"):
        pose_covariance(p, W, C[:2])
