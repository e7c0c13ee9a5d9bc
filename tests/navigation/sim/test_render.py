"""The simulated camera's two read-noise paths — fresh full-frame fields (exact) and the pooled
fields of :meth:`SimCameraConfig.realtime` (fast) — give the same images: bit-identical without
read noise, and with it the same pixel statistics and the same detected spot centroids up to the
per-frame pixel noise.  Both simulated worlds use the one renderer with the same options."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from navigation.markers.geometry import default_markers
from navigation.sim.camera import REALTIME_NOISE_POOL, SimCameraConfig, SimulatedStereoCamera
from navigation.sim.world import SimWorld
from navigation.vision.blobs import detect_blobs
from navigation.vision.camera import bumblebee2
from planning import se3
from planning.errors import InputError
from robot.sim.camera import LoopCamera

FRAMES = 30


@pytest.fixture(scope="module")
def rig():
    return bumblebee2()


@pytest.fixture(scope="module")
def scene():
    """The robot scene's two markers (10 LEDs) facing the camera at 0.6 m."""
    geoms = {m.name: m for m in default_markers()}
    leds, normals = [], []
    for name, x in (("T", 0.05), ("L", -0.05)):
        T = se3.frame_from_z((0.0, 0.5, -0.85), (x, 0.0, 0.6))
        g = geoms[name]
        n = np.array([0.0, 0.0, 1.0]) if g.normal is None else np.asarray(g.normal, float)
        leds.append(g.leds @ T[:3, :3].T + T[:3, 3])
        normals.append(np.repeat((T[:3, :3] @ n)[None], g.n_leds, axis=0))
    return np.concatenate(leds), np.concatenate(normals)


def _centroid_errors(rig, config, scene, n=FRAMES, seed=7):
    """(n, 2 images, N LEDs, 2) detected centroid − ideal spot centre [px]."""
    cam = SimulatedStereoCamera(rig, config, seed=seed)
    leds, normals = scene
    ideal = cam.render_points(leds, normals)
    out = []
    for _ in range(n):
        frame = cam.render(leds, normals)
        per = []
        for img, ref in ((frame.left, ideal.left_px), (frame.right, ideal.right_px)):
            c = detect_blobs(img).centroids
            assert len(c) == len(ref)
            nearest = np.argmin(np.linalg.norm(c[:, None] - ref[None], axis=2), axis=0)
            per.append(c[nearest] - ref)
        out.append(np.stack(per))
    return np.asarray(out)


def test_without_read_noise_both_paths_give_identical_images(rig, scene):
    leds, normals = scene
    occ = np.zeros((len(leds), 2), bool)
    occ[3, 1] = True
    for shot in (False, True):
        cfg = SimCameraConfig(read_noise=0.0, shot_noise=shot)
        exact = SimulatedStereoCamera(rig, cfg, seed=3)
        fast = SimulatedStereoCamera(rig, replace(cfg, noise_pool=2), seed=3)
        for _ in range(3):
            a = exact.render(leds, normals, occ, stray_points_cam=[[0.0, 0.05, 0.7]])
            b = fast.render(leds, normals, occ, stray_points_cam=[[0.0, 0.05, 0.7]])
            if not shot:  # with shot noise the pooled path's window draws shift the stream
                np.testing.assert_array_equal(a.left, b.left)
                np.testing.assert_array_equal(a.right, b.right)
            else:
                assert np.abs(a.left.astype(int) - b.left).max() <= 12  # shot noise only


def test_pooled_background_has_the_fresh_statistics(rig):
    exact = SimulatedStereoCamera(rig, SimCameraConfig(), seed=1)
    fast = SimulatedStereoCamera(rig, SimCameraConfig.realtime(), seed=1)
    empty = np.zeros((0, 3))
    a = np.stack([exact.render(empty).left for _ in range(3)]).astype(float)
    b = np.stack([fast.render(empty).left for _ in range(3)]).astype(float)
    expected_sd = np.sqrt(1.5**2 + 1 / 12)  # read noise + quantisation
    for img in (a, b):
        assert img.mean() == pytest.approx(8.0, abs=0.01)
        assert img.std() == pytest.approx(expected_sd, rel=0.01)
    # the pooled frames are not one field repeated
    assert np.mean(b[0] == b[1]) < 0.5


def test_pooled_path_detects_the_exact_paths_centroids(rig, scene):
    """Same seeded scene, both paths: per frame the detected centroids agree within 0.05 px
    (the pixel noise alone scatters them by ≈ 0.005 px); over 30 frames the mean centroid of
    every spot agrees within 0.006 px (≈ 5 standard errors) and the scatter within 20 %."""
    exact = _centroid_errors(rig, SimCameraConfig(), scene)
    fast = _centroid_errors(rig, SimCameraConfig.realtime(), scene)
    assert np.abs(exact - fast).max() < 0.05
    assert np.abs(exact.mean(axis=0) - fast.mean(axis=0)).max() < 0.006
    ratio = fast.std(axis=0).mean() / exact.std(axis=0).mean()
    assert 0.8 < ratio < 1.25
    assert 0.002 < exact.std(axis=0).mean() < 0.02


def test_centroid_noise_displaces_each_image_independently(rig, scene):
    errs = _centroid_errors(rig, SimCameraConfig.realtime(centroid_noise_px=0.1), scene)
    sd = errs.std(axis=0)
    assert float(np.sqrt(np.mean(sd**2))) == pytest.approx(0.1, rel=0.15)
    left_right = np.corrcoef(errs[:, 0, :, 0].ravel(), errs[:, 1, :, 0].ravel())[0, 1]
    assert abs(left_right) < 0.2


def test_both_worlds_use_one_renderer_with_the_same_options(rig):
    world = SimWorld.default(seed=2)
    robot = LoopCamera(rig, seed=2, centroid_noise_px=0.1)
    assert type(world.camera).render is SimulatedStereoCamera.render
    assert type(robot).render is SimulatedStereoCamera.render
    assert world.camera.config.noise_pool == REALTIME_NOISE_POOL
    # the freehand world jitters its LEDs in 3-D (SimWorld._jitter) instead of per image
    assert replace(world.camera.config, centroid_noise_px=0.1) == robot.config


def test_bad_options_are_refused():
    with pytest.raises(InputError, match="noise_pool"):
        SimCameraConfig(noise_pool=-1)
    with pytest.raises(InputError, match="centroid_noise_px"):
        SimCameraConfig(centroid_noise_px=float("nan"))
