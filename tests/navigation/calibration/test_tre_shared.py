"""The registration's TRE with the errors all fiducials share, against Monte Carlo
registrations of known fiducial errors (independent FLE plus a rigid error they share)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from navigation.calibration.registration import Registration
from navigation.calibration.tre_shared import (
    digitizer_tip_covariance,
    pivot_tip_covariance,
    radius_95,
    rigid_error_covariance,
    total_covariance,
)
from navigation.guidance.uncertainty import pivot_covariance, registration_covariance
from planning import se3
from planning.errors import InputError

# a spread stent's four beads and a target near them, ct [m]
FIDUCIALS = np.array(
    [[0.010, 0.030, 0.000], [0.028, 0.055, -0.004], [0.012, 0.078, 0.002], [-0.006, 0.052, 0.006]]
)
TARGET = np.array([0.014, 0.050, -0.012])
MARKER_CENTRE = np.array([0.020, -0.040, 0.030])  # the patient marker, ~0.1 m away


def _monte_carlo(n: int, fle: float, s_rot: float, s_trans: float, seed: int = 3) -> np.ndarray:
    """True TRE vectors [m] of ``n`` registrations whose digitized fiducials carry an
    independent isotropic error (3-D RMS ``fle``) and one rigid error shared by all of them
    (per-axis ``s_rot`` [rad] about MARKER_CENTRE, ``s_trans`` [m])."""
    rng = np.random.default_rng(seed)
    out = np.empty((n, 3))
    for k in range(n):
        T_shared = se3.from_rotvec(rng.normal(0.0, s_rot, 3))
        T_shared[:3, 3] = MARKER_CENTRE - T_shared[:3, :3] @ MARKER_CENTRE
        T_shared[:3, 3] += rng.normal(0.0, s_trans, 3)
        measured = se3.apply(T_shared, FIDUCIALS)
        measured += rng.normal(0.0, fle / math.sqrt(3.0), FIDUCIALS.shape)
        reg = Registration.fit(FIDUCIALS, measured)  # T_ct_patient: measured → ct
        # the target's true position in the "patient" frame is TARGET itself
        out[k] = reg.to_ct(TARGET) - TARGET
    return out


def test_shared_rigid_error_adds_to_fitzpatrick_as_a_covariance_sum() -> None:
    fle, s_rot, s_trans = 0.3e-3, math.radians(0.25), 0.1e-3
    e = _monte_carlo(2500, fle, s_rot, s_trans)
    fitz = registration_covariance(FIDUCIALS, TARGET, fle)
    shared = rigid_error_covariance(TARGET, MARKER_CENTRE, s_rot, s_trans)
    cov = total_covariance(fitz, {"patient_marker": shared})
    mse, predicted = float(np.mean(np.sum(e * e, axis=1))), float(np.trace(cov))
    # 2500 draws of a 3-D Gaussian: the mean square within ±5 % (≈ 3 σ of its estimate)
    assert mse == pytest.approx(predicted, rel=0.05)
    # the shared term is most of it here: Fitzpatrick's alone would be far too small
    assert np.trace(fitz) < 0.5 * mse
    # the 95 % radius holds 95 % of them (±1.5 %: 2500 draws, binomial σ 0.44 %)
    inside = np.mean(np.linalg.norm(e, axis=1) <= radius_95(cov))
    assert 0.935 <= inside <= 0.965
    assert np.mean(np.linalg.norm(e, axis=1) <= radius_95(fitz)) < 0.6


def test_rigid_error_covariance_is_translation_plus_rotation_about_the_centre() -> None:
    c = rigid_error_covariance(TARGET, MARKER_CENTRE, 0.0, 2e-4)
    assert np.allclose(c, 4e-8 * np.eye(3))
    r = TARGET - MARKER_CENTRE
    c = rigid_error_covariance(TARGET, MARKER_CENTRE, 1e-3, 0.0)
    # nothing along the lever; σ_θ |r| across it
    u = r / np.linalg.norm(r)
    assert u @ c @ u == pytest.approx(0.0, abs=1e-20)
    assert np.trace(c) == pytest.approx(2 * (1e-3 * np.linalg.norm(r)) ** 2, rel=1e-12)


def test_radius_95_is_the_chi_square_quantile_for_an_isotropic_error() -> None:
    s = 0.2e-3
    # χ²₃ at 95 % = 7.8147; the fixed draws give it within ±0.3 %
    assert radius_95(s * s * np.eye(3)) == pytest.approx(s * math.sqrt(7.814727903251178), rel=3e-3)
    # one axis only: 1.96 σ
    assert radius_95(np.diag([s * s, 0.0, 0.0])) == pytest.approx(1.959964 * s, rel=3e-3)
    with pytest.raises(InputError, match="level"):
        radius_95(np.eye(3), level=1.0)


def test_digitizer_tip_term_follows_the_pens_hold() -> None:
    cov_b = np.diag([1e-8, 4e-8, 9e-8])
    R = se3.from_rotvec([0.0, 0.0, math.pi / 2])[:3, :3]  # the pen's x along the patient's y
    got = digitizer_tip_covariance(np.stack([R, R, R]), cov_b)
    assert np.allclose(np.diag(got), [4e-8, 1e-8, 9e-8])
    with pytest.raises(InputError, match="R_patient_digitizer"):
        digitizer_tip_covariance(np.eye(3), cov_b)


def test_pivot_tip_covariance_keeps_a_floor_the_poses_cannot_average() -> None:
    rng = np.random.default_rng(0)
    R = np.stack([se3.from_rotvec(rng.normal(0, 0.3, 3))[:3, :3] for _ in range(60)])
    rms = 0.3e-3
    white = pivot_covariance(R, rms)
    got = pivot_tip_covariance(R, rms)
    assert np.allclose(got - white, rms * rms / 3.0 * np.eye(3))
    with pytest.raises(InputError, match="rms"):
        pivot_tip_covariance(R, -1.0)


def test_bad_spec_is_refused() -> None:
    with pytest.raises(InputError, match="sigma_rotation"):
        rigid_error_covariance(TARGET, MARKER_CENTRE, math.nan, 0.0)
    with pytest.raises(InputError, match="sigma_translation"):
        rigid_error_covariance(TARGET, MARKER_CENTRE, 0.0, -1e-3)
