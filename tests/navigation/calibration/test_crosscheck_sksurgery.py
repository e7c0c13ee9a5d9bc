"""Cross-checks against scikit-surgery on the same inputs (test-only peers).

Install: ``pip install --no-deps scikit-surgerycalibration scikit-surgerycore`` (with their
dependencies they replace ``cv2`` with opencv-contrib 4.x); the modules used here need only
numpy and scipy.  scikit-surgery works in mm; dentnav in m.

Where the methods are the same the numbers agree to 1e-9 (mm).  Differences in definitions:

* pivot residual: scikit-surgery's ``residual_error`` is the RMS over the 3N *components* of
  ``A x − b``; dentnav's ``rms`` is the RMS over the N poses of the 3-D distance
  ``‖R_k b_tip + p_k − b_post‖``, so ``residual_error = rms / √3`` for the same solution.
* sphere fit: both minimise ``Σ (‖p_k − c‖ − r)²`` then average ``R_kᵀ (c − p_k)``;
  scikit-surgery uses scipy's TRF with a finite-difference Jacobian (tolerance 1e-8), dentnav
  Gauss–Newton with the analytic one, so the centres agree to the optimiser tolerance.
* RANSAC: different sampling (Python ``random`` vs seeded numpy); with well-separated outliers
  both end with the same inlier set, and then with the same least-squares answer.  dentnav
  also re-selects inliers after the refit (scikit-surgery does not).
* TRE (Fitzpatrick 1998, eq. 46): ``compute_tre_from_fle`` takes and returns *squared*
  values (mean FLE², mean TRE²); dentnav's :func:`predict_tre` takes and returns RMS values.
  scikit-surgery 0.8.3 indexes the eigenvector matrix of ``np.linalg.eig`` by *rows* and
  passes each eigenvector to ``distance_from_line`` as a second *point* (the line through
  the centroid and that point), so its principal axes are the true ones only when the
  fiducials are centred at the origin with axis-aligned principal axes.  The values are
  compared there (equal to 1e-9); elsewhere dentnav's value is checked to be invariant to a
  rigid motion of fiducials and target, and against Monte Carlo in test_registration.py.
"""

import contextlib
import importlib.util
import io
import math
import random
from pathlib import Path

import numpy as np
import pytest
from sksurgerycalibration.algorithms import pivot as skpivot
from sksurgerycore.algorithms import errors as skerrors
from sksurgerycore.algorithms.procrustes import orthogonal_procrustes

from navigation.calibration.pivot import AlgebraicPivot, RobustPivot, SpherePivot
from navigation.calibration.registration import Registration, predict_tre
from navigation.sim.pivot import PivotSimulation
from planning import se3


def to_mm(T):
    return np.stack([se3.to_mm(Tk) for Tk in T])


@pytest.mark.parametrize("seed", range(5))
def test_pivot_aos_same_numbers(seed):
    T = PivotSimulation(max_tilt=math.radians(35)).poses(50, np.random.default_rng(seed))
    ours = AlgebraicPivot().solve(T)
    tip, post, residual = skpivot.pivot_calibration(to_mm(T))
    np.testing.assert_allclose(ours.tip_offset * 1e3, tip.ravel(), rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours.pivot_point * 1e3, post.ravel(), rtol=0, atol=1e-9)
    assert ours.rms * 1e3 / math.sqrt(3) == pytest.approx(residual, rel=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_pivot_sphere_same_sphere(seed):
    T = PivotSimulation(max_tilt=math.radians(35)).poses(60, np.random.default_rng(seed))
    ours = SpherePivot().solve(T)
    tip, post, residual = skpivot.pivot_calibration(to_mm(T), {"method": "sphere_fitting"})
    np.testing.assert_allclose(ours.pivot_point * 1e3, post, rtol=0, atol=1e-6)
    np.testing.assert_allclose(ours.tip_offset * 1e3, tip, rtol=0, atol=1e-6)
    assert ours.rms * 1e3 / math.sqrt(3) == pytest.approx(residual, rel=1e-6)


def test_pivot_ransac_same_consensus():
    rng = np.random.default_rng(4)
    sim = PivotSimulation(max_tilt=math.radians(35), led_noise=(1e-5, 1e-5, 3e-5))
    T = sim.poses(60, rng)
    bad = rng.choice(60, 8, replace=False)
    T[bad, :3, 3] += rng.normal(size=(8, 3)) * 0.01 + 0.005
    ours = RobustPivot(threshold=2e-3).solve(T)
    assert set(np.flatnonzero(~ours.inliers)) == set(bad)
    random.seed(0)
    with contextlib.redirect_stdout(io.StringIO()) as out:
        tip, post, residual = skpivot.pivot_calibration(
            to_mm(T), {"method": "ransac", "number_iterations": 50, "error_threshold": 2.0}
        )
    assert "used 52 matrices" in out.getvalue()
    np.testing.assert_allclose(ours.tip_offset * 1e3, tip.ravel(), rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours.pivot_point * 1e3, post.ravel(), rtol=0, atol=1e-9)
    assert ours.rms * 1e3 / math.sqrt(3) == pytest.approx(residual, rel=1e-9)


@pytest.mark.parametrize("n", [3, 4, 6])
def test_procrustes_same_numbers(n):
    rng = np.random.default_rng(n)
    ct = rng.uniform(-0.04, 0.04, (n, 3))
    T = se3.random_transform(rng, max_translation=0.2)
    pat = se3.apply(se3.invert(T), ct) + rng.normal(scale=0.2e-3, size=ct.shape)
    reg = Registration.fit(ct, pat)
    R, t, fre = orthogonal_procrustes(ct * 1e3, pat * 1e3)  # fixed = ct, moving = patient
    np.testing.assert_allclose(reg.T_ct_patient[:3, :3], R, rtol=0, atol=1e-9)
    np.testing.assert_allclose(reg.T_ct_patient[:3, 3] * 1e3, t.ravel(), rtol=0, atol=1e-9)
    assert reg.fre * 1e3 == pytest.approx(fre, rel=1e-9)
    sk_fre = skerrors.compute_fre(ct * 1e3, pat * 1e3, R, t)
    assert reg.fre * 1e3 == pytest.approx(sk_fre, rel=1e-9)


def test_procrustes_reflection_guard_agrees():
    rng = np.random.default_rng(9)
    ct = rng.uniform(-0.04, 0.04, (5, 3))
    pat = ct * [1, 1, -1]  # a mirror image: both must still return a proper rotation
    reg = Registration.fit(ct, pat)
    R, t, fre = orthogonal_procrustes(ct * 1e3, pat * 1e3)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(reg.T_ct_patient[:3, :3], R, rtol=0, atol=1e-9)
    np.testing.assert_allclose(reg.T_ct_patient[:3, 3] * 1e3, t.ravel(), rtol=0, atol=1e-9)
    assert reg.fre * 1e3 == pytest.approx(fre, rel=1e-9)


@pytest.mark.parametrize(
    "target_mm", [[10.0, 20.0, 5.0], [0.0, 0.0, 0.0], [-30.0, 5.0, 40.0], [3.0, -60.0, -8.0]]
)
def test_tre_same_numbers_on_centred_axis_aligned_fiducials(target_mm):
    F_mm = np.array(
        [[30.0, 0, 0], [-30, 0, 0], [0, 12, 0], [0, -12, 0], [0, 0, 4], [0, 0, -4]]
    )  # centroid 0, principal axes = x, y, z
    fle_mm = 0.3
    theirs = skerrors.compute_tre_from_fle(F_mm, fle_mm**2, np.array([target_mm]))
    ours = predict_tre(F_mm / 1e3, np.array(target_mm) / 1e3, fle_mm / 1e3)
    assert (ours * 1e3) ** 2 == pytest.approx(theirs, rel=1e-9)
    fre2 = skerrors.compute_fre_from_fle(F_mm, fle_mm**2)  # E[FRE²] = (1 − 2/N) FLE²
    reg = Registration(
        np.eye(4), math.sqrt(fre2) / 1e3, np.zeros(6), 1.0, F_mm / 1e3, F_mm / 1e3, ("",) * 6
    )
    assert reg.estimated_fle() * 1e3 == pytest.approx(fle_mm, rel=1e-12)


def test_tre_general_configuration_is_motion_invariant():
    rng = np.random.default_rng(3)
    F = np.array(
        [[0.030, 0.020, 0.010], [-0.028, 0.022, 0.012], [0.002, -0.025, 0.018], [0.0, 0.03, -0.01]]
    )
    target = np.array([0.012, 0.004, -0.005])
    ours = predict_tre(F, target, 0.25e-3)
    for _ in range(5):
        W = se3.random_transform(rng, max_translation=0.3)
        assert predict_tre(se3.apply(W, F), se3.apply(W, target), 0.25e-3) == pytest.approx(
            ours, rel=1e-9
        )


def test_benchmark_runs_and_agrees():
    path = Path(__file__).parents[3] / "benchmarks" / "bench_calibration.py"
    spec = importlib.util.spec_from_file_location("bench_calibration", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = bench.run_benchmark(n_poses=(40,), rounds=1, calls=2, seed=1)
    cases = out["cases"]
    assert set(cases) == {
        "pivot_algebraic_40", "pivot_sphere", "pivot_robust", "registration", "tre",
        "registration_and_tre",
    }  # fmt: skip
    assert cases["pivot_algebraic_40"]["max_abs_diff_mm"] < 1e-9
    assert cases["pivot_sphere"]["max_abs_diff_mm"] < 1e-6
    assert cases["registration"]["max_abs_diff"] < 1e-9
    for case in cases.values():
        assert case["dentnav_us"] > 0 and case["sksurgery_us"] > 0 and case["ratio"] > 0
