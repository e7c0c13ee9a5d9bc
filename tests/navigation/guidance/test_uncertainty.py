"""Tip uncertainty: the registration covariance against Fitzpatrick's formula and Monte Carlo,
the pivot covariance against Monte Carlo, and the chain's composition."""

import numpy as np
import pytest

from navigation.calibration.registration import predict_tre
from navigation.guidance.uncertainty import (
    CHI2_95,
    TipUncertainty,
    pivot_covariance,
    registration_covariance,
    tip_uncertainty,
)
from navigation.markers.rigid import rigid_fit
from planning import se3
from planning.errors import GeometryError, InputError

FIDS = np.array([[0.0, 0.0, 0.0], [0.044, 0.0, 0.0], [0.02, 0.012, 0.0], [0.01, 0.02, 0.015]])


def test_trace_is_fitzpatricks_tre():
    for target in ([0.02, 0.0, 0.03], [0.1, -0.05, 0.0]):
        cov = registration_covariance(FIDS[:3], target, 0.3e-3)
        assert np.sqrt(np.trace(cov)) == pytest.approx(
            predict_tre(FIDS[:3], target, 0.3e-3), rel=1e-12
        )


def test_registration_monte_carlo():
    """3000 noisy registrations: the TRE covariance at a target 40 mm off the fiducials."""
    rng = np.random.default_rng(0)
    fle = 0.3e-3
    target = np.array([0.03, 0.04, 0.02])
    errs = []
    for _ in range(3000):
        noisy = FIDS + rng.normal(size=FIDS.shape) * fle / np.sqrt(3)
        T = rigid_fit(noisy, FIDS).T_a_b  # true → noisy: the registration error
        errs.append(T[:3, :3] @ target + T[:3, 3] - target)
    emp = np.cov(np.asarray(errs).T)
    pred = registration_covariance(FIDS, target, fle)
    assert np.trace(emp) == pytest.approx(np.trace(pred), rel=0.07)
    assert np.linalg.eigvalsh(emp)[-1] == pytest.approx(np.linalg.eigvalsh(pred)[-1], rel=0.1)


def test_common_offset_adds_unreduced():
    c = np.diag([1e-8, 2e-8, 3e-8])
    a = registration_covariance(FIDS, [0, 0, 0.02], 0.2e-3)
    b = registration_covariance(FIDS, [0, 0, 0.02], 0.2e-3, c)
    assert np.allclose(b - a, c, atol=1e-20)


def test_pivot_covariance_monte_carlo():
    rng = np.random.default_rng(1)
    b_tip, b_post = np.array([0.01, -0.12, 0.03]), np.array([0.0, 0.0, 0.6])
    R = np.array([se3.from_rotvec(rng.normal(size=3) * 0.35)[:3, :3] for _ in range(40)])
    s = 0.2e-3
    sols = []
    for _ in range(1500):
        p = b_post - np.einsum("kij,j->ki", R, b_tip) + rng.normal(size=(40, 3)) * s
        M = np.zeros((120, 6))
        M[:, :3] = R.reshape(120, 3)
        M[:, 3:] = -np.tile(np.eye(3), (40, 1))
        x = np.linalg.lstsq(M, -p.reshape(-1), rcond=None)[0]
        sols.append(x[:3])
    emp = np.cov(np.asarray(sols).T)
    pred = pivot_covariance(R, s * np.sqrt(3))  # 3-D RMS of the residuals ≈ √3 σ
    assert np.trace(emp) == pytest.approx(np.trace(pred), rel=0.12)


def test_chain_composes_each_source_in_path():
    rng = np.random.default_rng(2)
    T_cam_patient = se3.make_transform(se3.from_rotvec([0.1, 0.2, 0.3])[:3, :3], (0, 0.02, 0.6))
    T_cam_tool = se3.make_transform(se3.from_rotvec([0.3, -0.1, 0.2])[:3, :3], (0.05, 0, 0.55))
    T_tool_tip = se3.make_transform(None, (0.0, -0.1, 0.02))
    T_path_ct = se3.make_transform(se3.from_rotvec([0.0, 0.5, 0.0])[:3, :3], (0.01, 0, 0))
    T_ct_patient = se3.make_transform(se3.from_rotvec([0.2, 0, 0.1])[:3, :3], (0.0, 0.03, 0))
    Z6 = np.zeros((6, 6))
    cov_tip = np.diag([1e-8, 4e-8, 9e-8])
    u = tip_uncertainty(
        T_cam_patient, T_cam_tool, T_tool_tip, T_path_ct, T_ct_patient,
        cov_tool=Z6, cov_patient=Z6, cov_tip=cov_tip, fiducials_ct=FIDS, fle_rms=0.0,
    )  # fmt: skip
    R_path_tool = (T_path_ct @ T_ct_patient @ se3.invert(T_cam_patient) @ T_cam_tool)[:3, :3]
    assert np.allclose(u.cov, R_path_tool @ cov_tip @ R_path_tool.T, atol=1e-20)
    assert u.shares()["tip_calibration"] == pytest.approx(1.0)
    # sampling from the predicted covariance: 95 % inside the ellipsoid
    L = np.linalg.cholesky(u.cov)
    inside = np.mean([u.contains(L @ rng.normal(size=3)) for _ in range(4000)])
    assert inside == pytest.approx(0.95, abs=0.01)


def test_bounds_of_a_known_covariance():
    u = TipUncertainty(np.diag([4e-8, 1e-8, 9e-8]), {})
    assert u.lateral_95 == pytest.approx(np.sqrt(CHI2_95[2] * 4e-8))
    assert u.depth_95 == pytest.approx(1.959964 * 3e-4, rel=1e-6)
    assert u.to_dict()["rms_mm"] == pytest.approx(np.sqrt(14e-8) * 1e3)


def test_bad_inputs_raise():
    with pytest.raises(InputError, match="fle"):
        registration_covariance(FIDS, [0, 0, 0], -1.0)
    with pytest.raises(GeometryError, match="≥ 3 fiducials"):
        registration_covariance(FIDS[:2], [0, 0, 0], 1e-4)
    with pytest.raises(GeometryError, match="collinear"):
        registration_covariance([[0, 0, 0], [0.01, 0, 0], [0.02, 0, 0]], [0, 0, 0], 1e-4)
    with pytest.raises(InputError, match="R_marker"):
        pivot_covariance(np.zeros((2, 3, 3)), 1e-4)
    with pytest.raises(InputError, match="rms"):
        pivot_covariance(np.repeat(np.eye(3)[None], 5, axis=0), float("nan"))
