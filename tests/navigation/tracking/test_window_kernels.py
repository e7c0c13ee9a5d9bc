"""The tracking mode's compiled kernels against their numpy twins, and the tracker on
both paths: the same identification, the same poses."""

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from navigation.markers.geometry import default_markers
from navigation.markers.identify.config import IdentifyConfig
from navigation.sim.bench_tracking import benchmark_designs, make_sequences, render
from navigation.sim.camera import SimCameraConfig, SimulatedStereoCamera
from navigation.tracking import fit_kernels
from navigation.tracking.pose_refine import RayNoise, gauss_newton
from navigation.tracking.tracker import Tracker, TrackerConfig
from navigation.tracking.window_fit import GateTables, fit, gates
from navigation.tracking.window_match import associate
from navigation.vision import kernels
from navigation.vision.camera import bumblebee2

pytest.importorskip("numba")

#: compiled once, on one xdist worker (tests/conftest.py)
pytestmark = pytest.mark.xdist_group("numba_kernels")

RIG = bumblebee2()


@pytest.fixture
def backend():
    before = kernels.backend()
    yield kernels.set_backend
    kernels.set_backend(before)


def _both(backend, fn):
    backend("numpy")
    a = fn()
    backend("numba")
    return a, fn()


def test_associate_kernel(backend):
    """Spots near the predictions (shifted per marker), strays, spots claimed twice, LED rows
    padded: the same spot indices."""
    rng = np.random.default_rng(4)
    for trial in range(200):
        J, n = rng.integers(1, 5), rng.integers(3, 7)
        pred = rng.uniform(0, 600, (2, J, n, 2))
        ok_led = rng.random(J * n) > 0.1
        shift = rng.normal(0, 2.0, (2, J, 1, 2))
        spots = pred + shift + rng.normal(0, 0.3, pred.shape)
        sides = []
        for s in range(2):
            pts = spots[s].reshape(-1, 2)[rng.random(J * n) > 0.2]
            extra = pred[s].reshape(-1, 2)[: rng.integers(0, 3)] + rng.normal(0, 4, (1, 2))
            stray = rng.uniform(0, 600, (rng.integers(0, 6), 2))
            side = np.vstack([pts, extra, stray])
            sides.append(side[rng.permutation(len(side))] if len(side) else np.zeros((1, 2)))
        m2 = np.repeat(rng.uniform(5, 30, J) ** 2, n)
        args = (pred, ok_led, m2, sides[0], sides[1], 8.0, 3.0)
        a, b = _both(backend, lambda args=args: associate(*args))
        np.testing.assert_array_equal(b, a)
        assert b.dtype == np.int64 or trial  # the numpy path's dtype (intp)


def _fit_case(rng, J=4, n=5):
    model = rng.normal(0, 0.03, (J, n, 3))
    R = Rotation.random(J, random_state=rng.integers(1 << 30)).as_matrix()
    t = rng.normal([0, 0, 0.5], 0.05, (J, 3))
    meas = model @ R.transpose(0, 2, 1) + t[:, None] + rng.normal(0, 1e-4, (J, n, 3))
    used = rng.random((J, n)) > 0.15
    used[:, :3] = True
    T = np.tile(np.eye(4), (J, 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = t + rng.normal(0, 0.01, (J, 3))
    return model, meas, used, T


def test_fit_and_gates_kernels(backend):
    """The SVD fits (a reflection among them) and every gate: rotations to rounding, the
    same verdicts and χ² to 1e-9 relative."""
    rng = np.random.default_rng(5)
    icfg = IdentifyConfig()
    for trial in range(40):
        model, meas, used, T = _fit_case(rng)
        if trial % 5 == 0:
            meas[0] = meas[0, :, ::-1]  # mirrored points: the reflection guard
        J, n = used.shape
        frag = rng.random((J, 1 << n)) > 0.7
        normals = rng.normal(size=(J, 3))
        tab = GateTables(frag, 1 << np.arange(n), normals, rng.random(J) > 0.3, True,
                         (3e-4, 2e-7, 1e-8), np.array([0.06, 0.0, 0.0]))  # fmt: skip
        cfg = dataclasses.replace(icfg, reject_fragile=bool(trial % 2), rms_abs_max_m=2e-4)
        age = rng.uniform(0, 0.05, J)
        count = used.sum(axis=1)

        def run(tab=tab, cfg=cfg, model=model, meas=meas, used=used, T=T, age=age, count=count):
            f = fit(model, meas, used)
            return f, gates(cfg, tab, f, meas, used, count, T, age)

        (fa, (oka, ca)), (fb, (okb, cb)) = _both(backend, run)
        for xa, xb in zip(fa, fb):
            np.testing.assert_allclose(xb, xa, rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(okb, oka)
        np.testing.assert_allclose(cb, ca, rtol=1e-9, atol=1e-12)


def test_gauss_newton_kernel():
    """The refit from a perturbed pose, a singular system and a step beyond the bound
    (those keep their start pose): the numpy loop's poses and residuals."""
    rng = np.random.default_rng(6)
    model, meas, used, T = _fit_case(rng, J=5, n=4)
    T[:, :3, :3] = Rotation.from_rotvec(rng.normal(0, 0.01, (5, 3))).as_matrix() @ T[:, :3, :3]
    W = np.tile(np.eye(3) * 1e8, (5, 4, 1, 1)) * used[..., None, None]
    W[1] = 0.0  # singular: NaN step, the start pose
    meas[2] += np.array([0.5, 0.0, 0.0])  # a step beyond MAX_STEP: the start pose
    a = gauss_newton(T, model, meas, W, 3)
    b = fit_kernels.gauss_newton(T, model, meas, W, 3)
    np.testing.assert_allclose(b[0], a[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(b[1], a[1], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(b[0][1], T[1])
    np.testing.assert_array_equal(b[0][2], T[2])
    assert not np.allclose(b[0][0], T[0])


@pytest.mark.parametrize("tolerance", [0.0, 5e-5])
def test_ray_weights_kernel(tolerance):
    """The refit's information matrices: RayNoise.weights times the LEDs used."""
    rng = np.random.default_rng(7)
    _, meas, used, _ = _fit_case(rng, J=3, n=5)
    noise = RayNoise(RIG, 0.1, tolerance=tolerance)
    want = noise.weights(meas) * used[..., None, None]
    got = fit_kernels.ray_weights(noise, meas, used)
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=0)


@pytest.mark.parametrize("tolerance", [0.0, 5e-5])
def test_refit_kernel(tolerance):
    """The windowed path's refit in one call: the numpy path's pose from the SVD fit,
    its information matrices (RayNoise.weights times the LEDs used) and its Gauss–Newton."""
    rng = np.random.default_rng(9)
    model, meas, used, T = _fit_case(rng, J=4, n=5)
    used[1, 4] = False
    T[:, :3, :3] = Rotation.from_rotvec(rng.normal(0, 0.01, (4, 3))).as_matrix() @ T[:, :3, :3]
    noise = RayNoise(RIG, 0.1, tolerance=tolerance)
    W = noise.weights(meas) * used[..., None, None]
    want = gauss_newton(T, model, meas, W, 2)
    got = fit_kernels.refit(noise, T[:, :3, :3].copy(), T[:, :3, 3].copy(), model, meas, used, 2)
    np.testing.assert_allclose(got[0], want[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[1], want[1], rtol=0, atol=1e-12)
    assert not np.allclose(got[0], T)  # it moved


@pytest.mark.parametrize("crowded", [False, True], ids=["3_markers", "12_markers_50_strays"])
def test_tracker_on_both_paths(backend, crowded):
    """Live sequences (windows, losses, full searches): every frame the same kind of search,
    statuses and LEDs, points to 1e-12 m and poses to 1e-9 m / 1e-9 rad."""
    markers = default_markers() + (benchmark_designs(9) if crowded else [])
    seqs = make_sequences(RIG, markers, 60, seed=1 if crowded else 0,
                          **({"depth": (0.5, 0.75), "min_separation_px": 70.0} if crowded else {}))  # fmt: skip
    cam = SimulatedStereoCamera(RIG, SimCameraConfig(centroid_noise_px=0.1), seed=0)
    frames = render(cam, markers, seqs, stray=50 if crowded else 3)

    def run():
        trk = Tracker(RIG, markers, TrackerConfig())
        return [trk.process(f) for f in frames]

    a, b = _both(backend, run)
    windowed = posed = 0
    for ra, rb in zip(a, b):
        assert (ra.windows is None) == (rb.windows is None)
        windowed += ra.windows is not None
        np.testing.assert_allclose(rb.points.points, ra.points.points, rtol=0, atol=1e-12)
        for name, pa in ra.markers.items():
            pb = rb.markers[name]
            assert (pb.status, pb.leds_used) == (pa.status, pa.leds_used)
            if pa.has_pose:
                posed += 1
                np.testing.assert_allclose(pb.T_cam_marker, pa.T_cam_marker, rtol=0, atol=1e-9)
    assert windowed > len(frames) // 2 and posed > len(frames)
