"""Marker characterisation by generalised Procrustes analysis (navigation.markers.characterise)."""

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from navigation.markers.characterise import CharacteriseConfig, characterise
from navigation.markers.geometry import default_marker
from navigation.markers.rigid import rigid_fit
from navigation.tracking.pose_refine import RayNoise
from navigation.vision.camera import bumblebee2
from planning import se3
from planning.errors import CalibrationError, GeometryError, InputError, ShapeError

DESIGN = default_marker("T")
OFFSET = 0.05e-3  # per-axis σ of the LEDs as built [m] (the error model's)
TILT = math.radians(30.0)


def _as_built(seed: int):
    rng = np.random.default_rng([seed, 1])
    return replace(DESIGN, leds=DESIGN.leds + rng.normal(0.0, OFFSET, DESIGN.leds.shape))


def _in_design_gauge(leds):
    """``leds`` moved by the rigid fit onto the design: the frame a characterisation is in."""
    T = rigid_fit(DESIGN.leds, leds).T_a_b
    return se3.apply(T, leds)


def _poses(rng, n, tilt=TILT):
    """``n`` poses facing the camera ~0.55 m away, tilted by up to ``tilt``."""
    face = Rotation.from_euler("x", 180.0, degrees=True).as_matrix()
    out = np.empty((n, 4, 4))
    for k in range(n):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        R = Rotation.from_rotvec(axis * tilt * math.sqrt(rng.uniform())).as_matrix() @ face
        out[k] = se3.make_transform(R, np.array([0.02, 0.0, 0.55]) + rng.normal(0, 0.01, 3))
    return out


def _frames(leds, poses):
    return np.einsum("fij,nj->fni", poses[:, :3, :3], leds) + poses[:, None, :3, 3]


def test_exact_points_give_the_as_built_geometry_in_the_design_frame():
    built = _as_built(0)
    P = _frames(built.leds, _poses(np.random.default_rng(2), 30))
    c = characterise(DESIGN, P)
    np.testing.assert_allclose(c.geometry.leds, _in_design_gauge(built.leds), atol=1e-9)
    assert c.geometry.name == DESIGN.name
    np.testing.assert_array_equal(c.geometry.normal, DESIGN.normal)
    np.testing.assert_allclose(c.change, c.geometry.leds - DESIGN.leds)
    assert c.frames == 30 and np.all(c.residual_rms < 1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_isotropic_noise_recovered_within_its_standard_error(seed):
    """σ per axis and F frames: each LED's mean is off by ~σ/√F per axis; 3-D error within
    5·σ·√3/√F, and the predicted standard error is that figure (to 30 %: the gauge and
    the poses take some of it)."""
    rng = np.random.default_rng([seed, 2])
    built, sigma, F = _as_built(seed), 0.02e-3, 100
    P = _frames(built.leds, _poses(rng, F)) + rng.normal(0.0, sigma, (F, DESIGN.n_leds, 3))
    c = characterise(DESIGN, P)
    err = np.linalg.norm(c.geometry.leds - _in_design_gauge(built.leds), axis=1)
    expected = sigma * math.sqrt(3.0 / F)
    assert np.all(err < 5.0 * expected)
    # much closer than the design, which is off by the manufacturing offsets
    design_err = np.linalg.norm(DESIGN.leds - _in_design_gauge(built.leds), axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.3 * np.sqrt(np.mean(design_err**2))
    np.testing.assert_allclose(c.standard_error, expected, rtol=0.3)
    # each frame's pose takes 6 of its 3N degrees of freedom out of the residuals
    n = DESIGN.n_leds
    rms = math.sqrt(float(np.mean(c.residual_rms**2)))
    assert rms == pytest.approx(sigma * math.sqrt((3 * n - 6) / n), rel=0.1)


def test_stereo_weights_recover_the_geometry_and_predict_their_error():
    """The tracker's anisotropic noise (depth ~9× the lateral σ at 0.55 m), weighted by its
    information matrices: each LED within 4 of its predicted 3-D standard errors, the χ²
    per degree of freedom ≈ 1."""
    rng = np.random.default_rng(7)
    built, F = _as_built(7), 150
    noise = RayNoise(bumblebee2(), 0.1)
    P = _frames(built.leds, _poses(rng, F))
    W = noise.weights(P)
    L = np.linalg.cholesky(np.linalg.inv(W))
    P = P + np.einsum("fnij,fnj->fni", L, rng.normal(size=P.shape))
    c = characterise(DESIGN, P, W)
    err = np.linalg.norm(c.geometry.leds - _in_design_gauge(built.leds), axis=1)
    assert np.all(err < 4.0 * c.standard_error)
    assert 0.8 < c.reduced_chi2 < 1.2
    # the lateral σ is 0.05 mm a frame: the characterised LEDs a few µm, a fifth of the offsets
    assert c.tolerance < OFFSET / 4.0
    design_err = np.linalg.norm(DESIGN.leds - _in_design_gauge(built.leds), axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.3 * np.sqrt(np.mean(design_err**2))


def test_invariant_to_the_frames_poses_and_order():
    rng = np.random.default_rng(3)
    built = _as_built(3)
    P = _frames(built.leds, _poses(rng, 40)) + rng.normal(0.0, 0.02e-3, (40, 5, 3))
    a = characterise(DESIGN, P)
    T = se3.make_transform(Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix(), [0.1, -0.05, 0.2])
    moved = characterise(DESIGN, se3.apply(T, P.reshape(-1, 3)).reshape(P.shape))
    np.testing.assert_allclose(moved.geometry.leds, a.geometry.leds, atol=1e-10)
    shuffled = characterise(DESIGN, P[rng.permutation(len(P))])
    np.testing.assert_allclose(shuffled.geometry.leds, a.geometry.leds, atol=1e-10)
    np.testing.assert_allclose(moved.standard_error, a.standard_error, rtol=1e-6)


def test_to_dict_in_millimetres():
    built = _as_built(4)
    P = _frames(built.leds, _poses(np.random.default_rng(4), 25))
    d = characterise(DESIGN, P).to_dict()
    assert d["marker"] == "T" and d["frames"] == 25
    np.testing.assert_allclose(
        d["change_mm"], (_in_design_gauge(built.leds) - DESIGN.leds) * 1e3, atol=1e-5
    )


# --- refusals -------------------------------------------------------------------------------


def _good(n=30, seed=5):
    return _frames(_as_built(seed).leds, _poses(np.random.default_rng(seed), n))


def test_too_few_frames():
    with pytest.raises(CalibrationError, match=r"characterisation frames: got 19, expected ≥ 20"):
        characterise(DESIGN, _good(19))


def test_too_few_views():
    P = _frames(_as_built(6).leds, _poses(np.random.default_rng(6), 30, tilt=math.radians(3)))
    with pytest.raises(GeometryError, match=r"rotation spread: got [0-9.]+°, expected ≥ 10\.0°"):
        characterise(DESIGN, P)


def test_mismatched_led_count():
    with pytest.raises(ShapeError, match=r"points: got 4 LEDs per frame, expected the 5 LEDs"):
        characterise(DESIGN, _good()[:, :4])
    with pytest.raises(ShapeError, match=r"points: got shape \(30, 15\)"):
        characterise(DESIGN, _good().reshape(30, 15))


def test_bad_weights_and_points():
    P = _good()
    with pytest.raises(ShapeError, match=r"weights: got shape \(30, 5, 3\)"):
        characterise(DESIGN, P, np.ones((30, 5, 3)))
    with pytest.raises(InputError, match=r"weights: .*expected symmetric positive-definite"):
        characterise(DESIGN, P, np.zeros((30, 5, 3, 3)))
    P[3, 2, 1] = np.nan
    with pytest.raises(InputError, match=r"points: got non-finite entries"):
        characterise(DESIGN, P)
    with pytest.raises(InputError, match=r"design: got ndarray, expected a MarkerGeometry"):
        characterise(DESIGN.leds, _good())


def test_no_convergence():
    P = _good() + np.random.default_rng(8).normal(0.0, 0.05e-3, (30, 5, 3))
    cfg = CharacteriseConfig(max_iterations=1, tolerance=1e-15)
    with pytest.raises(CalibrationError, match=r"characterisation of marker 'T'.*convergence"):
        characterise(DESIGN, P, config=cfg)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"min_frames": 2}, r"CharacteriseConfig\.min_frames: got 2, expected an integer ≥ 3"),
        ({"max_iterations": 0}, r"CharacteriseConfig\.max_iterations: got 0"),
        ({"min_spread": -0.1}, r"CharacteriseConfig\.min_spread: got -0\.1, expected 0–π rad"),
        ({"tolerance": 0.0}, r"CharacteriseConfig\.tolerance: got 0, expected > 0 m"),
    ],
)
def test_config_refusals(changes, match):
    with pytest.raises(InputError, match=match):
        CharacteriseConfig(**changes)
