"""Anisotropic (stereo-noise weighted) marker pose refinement."""

import numpy as np
import pytest

from navigation.camera import bumblebee2
from navigation.markers import default_markers
from navigation.rigid import rigid_fit
from planning import se3
from robot.marker_refine import RayNoise, point_weights, refine_pose


def test_weights_match_the_stereo_depth_formula():
    rig = bumblebee2()
    p = np.array([[0.06, 0.0, 0.6]])
    W = point_weights(p, rig, 0.1)[0]
    ray, (s_lat, s_ray) = RayNoise(rig, 0.1)(p[0])
    assert ray @ W @ ray == pytest.approx(1 / s_ray**2)
    # DESIGN.md: ≈ 0.26 mm per 0.1 px of disparity at 500 mm; √2 for two noisy images
    z = 0.6
    assert s_ray == pytest.approx(np.sqrt(2) * z * z * 0.1 / (rig.left.fx * rig.baseline))
    assert s_ray / s_lat > 5


def test_exact_points_give_the_exact_pose():
    m = default_markers()[0]
    T = se3.from_rotvec((0.4, -0.2, 0.1), (0.02, -0.03, 0.6))
    meas = m.leds @ T[:3, :3].T + T[:3, 3]
    W = point_weights(meas, bumblebee2(), 0.1)
    T0 = T @ se3.from_rotvec((0.01, -0.02, 0.01), (1e-3, 0, 0))
    assert np.allclose(refine_pose(T0, m.leds, meas, W, iterations=6), T, atol=1e-9)


def test_weighted_fit_beats_svd_under_anisotropic_noise():
    """Seeded noise drawn from the stereo model: the refined rotation is better than SVD's
    for a marker seen at a slant."""
    rig = bumblebee2()
    m = default_markers()[1]
    rng = np.random.default_rng(0)
    T = se3.frame_from_z((0.0, 0.6, -0.8), (0.0, 0.05, 0.6))
    pts = m.leds @ T[:3, :3].T + T[:3, 3]
    noise = RayNoise(rig, 0.1)
    err_svd, err_ref = [], []
    for _ in range(200):
        meas = []
        for p in pts:
            ray, (sl, sr) = noise(p)
            e = rng.normal(size=3) * sl
            e = e - (e @ ray) * ray + rng.normal() * sr * ray
            meas.append(p + e)
        meas = np.array(meas)
        T_svd = rigid_fit(meas, m.leds).T_a_b
        T_ref = refine_pose(T_svd, m.leds, meas, point_weights(meas, rig, 0.1))
        err_svd.append(se3.rotation_distance(T_svd, T))
        err_ref.append(se3.rotation_distance(T_ref, T))
    assert np.mean(err_ref) < 0.6 * np.mean(err_svd)
