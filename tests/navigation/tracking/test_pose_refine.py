"""Anisotropic (stereo-noise weighted) marker pose refinement."""

import numpy as np
import pytest

from navigation.markers.geometry import default_markers
from navigation.markers.pose import MarkerPose, MarkerStatus
from navigation.markers.rigid import rigid_fit
from navigation.sim.bench_tracking import make_scenes, render
from navigation.sim.camera import SimulatedStereoCamera
from navigation.tracking.pose_refine import (
    PoseRefiner,
    RayNoise,
    cayley_batch,
    exp_so3_batch,
    normal_equations,
    point_weights,
    refine_markers,
    refine_pose,
    refine_poses,
)
from navigation.tracking.tracker import Tracker, TrackerConfig
from navigation.vision.camera import bumblebee2
from planning import se3
from planning.errors import InputError, ShapeError

RIG = bumblebee2()


def _noisy(pts, noise, rng):
    """Points displaced by the stereo model: σ_lat across the ray, σ_ray along it."""
    out = []
    for p in pts:
        ray, (sl, sr) = noise(p)
        e = rng.normal(size=3) * sl
        e = e - (e @ ray) * ray + rng.normal() * sr * ray
        out.append(p + e)
    return np.array(out)


def test_weights_match_the_stereo_depth_formula():
    p = np.array([[0.06, 0.0, 0.6]])
    W = point_weights(p, RIG, 0.1)[0]
    ray, (s_lat, s_ray) = RayNoise(RIG, 0.1)(p[0])
    assert ray @ W @ ray == pytest.approx(1 / s_ray**2)
    side = np.cross(ray, (1.0, 0.0, 0.0))
    side /= np.linalg.norm(side)
    assert side @ W @ side == pytest.approx(1 / s_lat**2)
    # DESIGN.md: ≈ 0.26 mm per 0.1 px of disparity at 500 mm; √2 for two noisy images
    z = 0.6
    assert s_ray == pytest.approx(np.sqrt(2) * z * z * 0.1 / (RIG.left.fx * RIG.baseline))
    assert s_ray / s_lat == pytest.approx(2 * z / RIG.baseline)
    # the centroid of n points: σ/√n
    assert RayNoise(RIG, 0.1, 4)(p[0])[1][1] == pytest.approx(s_ray / 2)


def test_exact_points_give_the_exact_pose():
    m = default_markers()[0]
    T = se3.from_rotvec((0.4, -0.2, 0.1), (0.02, -0.03, 0.6))
    meas = m.leds @ T[:3, :3].T + T[:3, 3]
    W = point_weights(meas, RIG, 0.1)
    T0 = T @ se3.from_rotvec((0.01, -0.02, 0.01), (1e-3, 0, 0))
    assert np.allclose(refine_pose(T0, m.leds, meas, W, iterations=6), T, atol=1e-9)
    # the default two steps from a noise-sized start already land on it
    assert np.allclose(refine_pose(T0, m.leds, meas, W), T, atol=1e-7)


def test_gradient_and_hessian_match_finite_differences():
    """``∂E/∂(ω, δt) = −2 g`` and ``∂²E = 2 H`` up to the residual term (small here)."""
    m = default_markers()[1]
    rng = np.random.default_rng(3)
    T = se3.from_rotvec((0.3, 0.5, -0.2), (-0.04, 0.02, 0.55))
    meas = _noisy(m.leds @ T[:3, :3].T + T[:3, 3], RayNoise(RIG, 0.1), rng)
    W = point_weights(meas, RIG, 0.1)[None]
    R, t = T[None, :3, :3], T[None, :3, 3]
    H, g, E = normal_equations(R, t, m.leds[None], meas[None], W)

    def cost(xi):
        R2 = (se3.exp_so3(xi[:3]) @ T[:3, :3])[None]
        return normal_equations(R2, t + xi[3:], m.leds[None], meas[None], W)[2][0]

    h = np.r_[np.full(3, 1e-6), np.full(3, 1e-7)]
    grad = np.array(
        [(cost(h[k] * e) - cost(-h[k] * e)) / (2 * h[k]) for k, e in enumerate(np.eye(6))]
    )
    assert grad == pytest.approx(-2 * g[0], rel=1e-4, abs=1e-6 * np.abs(g).max())
    # the residual is noise-sized, so the Gauss–Newton Hessian is the true one to ~1 %
    hh = np.r_[np.full(3, 1e-4), np.full(3, 1e-5)]
    hess = np.empty((6, 6))
    for i, ei in enumerate(np.eye(6)):
        for j, ej in enumerate(np.eye(6)):
            a, b = hh[i] * ei, hh[j] * ej
            hess[i, j] = (cost(a + b) - cost(a - b) - cost(b - a) + cost(-a - b)) / (
                4 * hh[i] * hh[j]
            )
    assert np.abs(hess - 2 * H[0]).max() < 0.02 * np.abs(2 * H[0]).max()
    assert E[0] == pytest.approx(cost(np.zeros(6)))


def test_weighted_fit_beats_svd_under_anisotropic_noise():
    """Seeded noise drawn from the stereo model: the refined rotation is far better than
    SVD's for a marker seen at a slant (measured: rotation 0.19×, position 0.55×)."""
    m = default_markers()[1]
    rng = np.random.default_rng(0)
    T = se3.frame_from_z((0.0, 0.6, -0.8), (0.0, 0.05, 0.6))
    pts = m.leds @ T[:3, :3].T + T[:3, 3]
    noise = RayNoise(RIG, 0.1)
    err_svd, err_ref, pos_svd, pos_ref = [], [], [], []
    for _ in range(200):
        meas = _noisy(pts, noise, rng)
        T_svd = rigid_fit(meas, m.leds).T_a_b
        T_ref = refine_pose(T_svd, m.leds, meas, point_weights(meas, RIG, 0.1))
        err_svd.append(se3.rotation_distance(T_svd, T))
        err_ref.append(se3.rotation_distance(T_ref, T))
        pos_svd.append(np.linalg.norm(T_svd[:3, 3] - T[:3, 3]))
        pos_ref.append(np.linalg.norm(T_ref[:3, 3] - T[:3, 3]))
    assert np.mean(err_ref) < 0.4 * np.mean(err_svd)
    assert np.mean(pos_ref) < 0.8 * np.mean(pos_svd)  # and the position better too


def test_batch_equals_one_by_one_and_pads():
    """A batch of markers with 5 and 4 LEDs (zero-weight padding) gives each marker's pose."""
    ms = default_markers()
    rng = np.random.default_rng(5)
    noise = RayNoise(RIG, 0.1)
    poses, index, pts = {}, {}, []
    singles = {}
    for m, rv, tr, leds in (
        (ms[0], (0.2, 0.4, 0.0), (0.05, 0.0, 0.6), (0, 1, 2, 3, 4)),
        (ms[1], (-0.3, 0.1, 0.2), (-0.05, 0.03, 0.55), (0, 2, 3, 4)),
    ):
        T = se3.from_rotvec(rv, tr)
        meas = _noisy(m.leds[list(leds)] @ T[:3, :3].T + T[:3, 3], noise, rng)
        T_svd = rigid_fit(meas, m.leds[list(leds)]).T_a_b
        status = MarkerStatus.OK if len(leds) == 5 else MarkerStatus.PARTIAL
        poses[m.name] = MarkerPose(m.name, status, T_svd, 0.0, leds, 1.5)
        index[m.name] = tuple(range(len(pts), len(pts) + len(leds)))
        pts.extend(meas)
        singles[m.name] = refine_pose(T_svd, m.leds[list(leds)], meas, noise.weights(meas))
    poses["Seven"] = MarkerPose.missing("Seven", 1.5)
    out = refine_markers(poses, index, np.array(pts), ms, noise, iterations=2)
    assert out["Seven"] is poses["Seven"]
    for name in ("T", "L"):
        assert np.allclose(out[name].T_cam_marker, singles[name], atol=1e-12)
        assert out[name].status is poses[name].status
        assert out[name].leds_used == poses[name].leds_used
        assert out[name].timestamp == 1.5
        assert 0 < out[name].rms < 1e-3


def test_batched_exponential_matches_planning_se3():
    rng = np.random.default_rng(1)
    w = np.r_[rng.normal(size=(20, 3)), [[0.0, 0, 0], [1e-6, -2e-6, 0], [0, 0, np.pi]]]
    want = np.array([se3.exp_so3(v) for v in w])
    assert np.allclose(exp_so3_batch(w), want, atol=1e-14)
    C = cayley_batch(w)
    assert np.allclose(C @ C.transpose(0, 2, 1), np.eye(3), atol=1e-14)
    small = 0.02 * w[:20] / np.linalg.norm(w[:20], axis=1, keepdims=True)
    gap = np.abs(cayley_batch(small) - exp_so3_batch(small)).max()
    assert 1e-7 < gap < 0.02**3 / 6  # second-order agreement, not more


def test_degenerate_fit_keeps_the_start_pose():
    """Collinear LEDs leave the rotation about their line free: a singular system (exactly
    collinear) or a huge step (nearly) keeps the start pose, without spoiling the batch."""
    m = default_markers()[0]
    rng = np.random.default_rng(2)
    noise = RayNoise(RIG, 0.1)
    T_good = se3.from_rotvec((0.2, 0.4, 0.0), (0.05, 0.0, 0.6))
    meas_good = _noisy(m.leds @ T_good[:3, :3].T + T_good[:3, 3], noise, rng)
    T_svd = rigid_fit(meas_good, m.leds).T_a_b
    T0 = se3.from_rotvec((0.1, 0.0, 0.0), (0.0, 0.0, 0.6))
    for direction, wobble in (((1.0, 0, 0), 0.0), ((0.6, 0.8, 0), 1e-12)):
        line = np.outer(np.linspace(0, 0.04, 5), direction)
        line[2, 2] += wobble
        meas_line = _noisy(line @ T0[:3, :3].T + T0[:3, 3], noise, rng)
        out = refine_poses(
            np.stack([T_svd, T0]),
            np.stack([m.leds, line]),
            np.stack([meas_good, meas_line]),
            noise.weights(np.stack([meas_good, meas_line])),
        )
        assert np.array_equal(out[1], T0)
        assert se3.rotation_distance(out[0], T_good) < se3.rotation_distance(T_svd, T_good)


def test_bad_input_raises_project_errors():
    m = default_markers()[0]
    T = se3.from_rotvec((0, 0, 0), (0, 0, 0.6))
    meas = m.leds + T[:3, 3]
    W = point_weights(meas, RIG, 0.1)
    with pytest.raises(ShapeError, match="model_points"):
        refine_pose(T, m.leds[:2], meas[:2], W[:2])
    with pytest.raises(ShapeError, match="measured"):
        refine_pose(T, m.leds, meas[:4], W)
    with pytest.raises(ShapeError, match="weights"):
        refine_pose(T, m.leds, meas, W[:, :2])
    with pytest.raises(ShapeError, match="T0"):
        refine_pose(T[:3], m.leds, meas, W)
    bad = meas.copy()
    bad[0, 0] = np.nan
    with pytest.raises(InputError, match="measured"):
        refine_pose(T, m.leds, bad, W)
    with pytest.raises(InputError, match="iterations"):
        refine_poses(T[None], m.leds[None], meas[None], W[None], iterations=0)
    with pytest.raises(InputError, match="sigma_px"):
        RayNoise(RIG, 0.0)
    with pytest.raises(InputError, match="rig"):
        RayNoise("bumblebee", 0.1)
    with pytest.raises(ShapeError, match="points"):
        point_weights(meas[:, :2], RIG, 0.1)


def test_refiner_bad_input():
    with pytest.raises(InputError, match="noise"):
        PoseRefiner(default_markers(), 0.1)
    with pytest.raises(InputError, match="iterations"):
        PoseRefiner(default_markers(), RayNoise(RIG, 0.1), iterations=0)


def test_tracker_refits_its_poses():
    """Image-level: the tracker's refit (default on) beats its SVD poses in rotation on the
    benchmark scenes (RMS ratio measured 0.35), keeps every status, and the option is
    validated."""
    cam = SimulatedStereoCamera(RIG, seed=4)
    ms = default_markers()
    scenes = make_scenes(RIG, ms, 30, seed=4)
    frames = render(cam, ms, scenes, stray=3)
    on, off = Tracker(RIG, ms), Tracker(RIG, ms, TrackerConfig(refine_poses=False))
    err_on, err_off = [], []
    for frame, truth in zip(frames, scenes):
        a, b = on.process(frame), off.process(frame)
        for m, T in zip(ms, truth):
            pa, pb = a.markers[m.name], b.markers[m.name]
            assert pa.status is pb.status and pa.leds_used == pb.leds_used
            if pa.has_pose:
                err_on.append(se3.rotation_distance(pa.T_cam_marker, T))
                err_off.append(se3.rotation_distance(pb.T_cam_marker, T))
    assert len(err_on) > 60
    assert np.sqrt(np.mean(np.square(err_on))) < 0.5 * np.sqrt(np.mean(np.square(err_off)))
    with pytest.raises(InputError, match="refine_iterations"):
        TrackerConfig(refine_iterations=0)


def test_a_manufacturing_tolerance_adds_to_every_point():
    """W = (I − rrᵀ)/(σ_lat² + t²) + rrᵀ/(σ_ray² + t²): the point's covariance plus t² I."""
    from navigation.tracking.pose_refine import RayNoise
    from navigation.vision.camera import bumblebee2

    rig = bumblebee2()
    p = np.array([[0.03, -0.02, 0.55], [-0.05, 0.04, 0.7]])
    plain, tol = RayNoise(rig, 0.1), RayNoise(rig, 0.1, tolerance=0.05e-3)
    for W0, W1 in zip(plain.weights(p), tol.weights(p)):
        assert np.allclose(np.linalg.inv(W1), np.linalg.inv(W0) + (0.05e-3) ** 2 * np.eye(3),
                           rtol=1e-9, atol=1e-18)  # fmt: skip
    assert np.array_equal(RayNoise(rig, 0.1, tolerance=0.0).weights(p), plain.weights(p))
    with pytest.raises(InputError, match="tolerance"):
        RayNoise(rig, 0.1, tolerance=-1.0)
