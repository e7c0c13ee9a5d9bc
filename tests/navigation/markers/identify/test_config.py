"""Noise model and configuration of the identification (navigation.markers.identify.config)."""

import numpy as np
import pytest

from navigation.markers.identify.config import IdentifyConfig, NoiseModel
from navigation.vision.camera import bumblebee2
from planning.errors import InputError


def test_noise_model_from_rig():
    nm = NoiseModel.from_rig(bumblebee2(), 0.1)
    assert nm.focal_px == pytest.approx(810.8, abs=0.2)
    assert nm.baseline_m == pytest.approx(0.12, abs=1e-6)
    np.testing.assert_allclose(nm.rig_center, (0.06, 0, 0), atol=1e-3)
    _, var_ray, var_lat = nm.sigmas(np.array([[0.0, 0.0, 0.5]]))
    # DESIGN.md: depth noise ≈ 0.26 mm per 0.1 px of disparity at 500 mm (×√2 here:
    # both centroids carry 0.1 px) plus the LED tolerance
    assert np.sqrt(var_ray[0]) == pytest.approx(np.hypot(0.26e-3 * np.sqrt(2), 1e-4), rel=0.05)
    assert np.sqrt(var_lat[0]) < np.sqrt(var_ray[0]) / 3


def test_sigmas_formula():
    """σ_lat = Z·σ_px/f and σ_ray = Z²·√2·σ_px/(f·B), Z from the rig centre."""
    nm = NoiseModel(focal_px=800.0, baseline_m=0.1, centroid_noise_px=0.2, led_tolerance_m=0.0)
    rays, var_ray, var_lat = nm.sigmas(np.array([[0.06, 0.0, 0.4], [0.06, 0.3, 0.4]]))
    z = np.array([0.4, 0.5])
    np.testing.assert_allclose(np.sqrt(var_lat), z * 0.2 / 800.0)
    np.testing.assert_allclose(np.sqrt(var_ray), z**2 * np.sqrt(2) * 0.2 / (800.0 * 0.1))
    np.testing.assert_allclose(rays, [[0, 0, 1], [0, 0.6, 0.8]])


def test_validation():
    with pytest.raises(InputError, match=r"NoiseModel\.focal_px"):
        NoiseModel(focal_px=0.0)
    with pytest.raises(InputError, match=r"NoiseModel\.led_tolerance_m"):
        NoiseModel(led_tolerance_m=-1e-4)
    with pytest.raises(InputError, match=r"IdentifyConfig\.min_facing_cos"):
        IdentifyConfig(min_facing_cos=1.0)
    with pytest.raises(InputError, match=r"IdentifyConfig\.max_chi_3"):
        IdentifyConfig(max_chi_3=float("nan"))
