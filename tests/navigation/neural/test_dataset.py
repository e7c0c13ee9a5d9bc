"""Simulated training data: labels agree with the camera model; Fig. 9 grid; congruent views."""

import numpy as np
import pytest

from navigation.markers.geometry import default_markers
from navigation.neural.dataset import (
    DatasetConfig,
    grid_rotations,
    marker_samples,
    random_rotations,
    stray_samples,
    training_set,
)
from navigation.vision.camera import bumblebee2
from planning.errors import InputError
from planning.se3 import apply, rotation_angle


@pytest.fixture(scope="module")
def cam():
    return bumblebee2().left


@pytest.fixture(scope="module")
def markers():
    return default_markers()


def test_pixels_and_poses_agree(cam, markers):
    s = marker_samples(markers, cam, np.random.default_rng(0), 300)
    for i in range(0, len(s), 7):
        if s.marker[i] < 0:
            continue
        m = markers[s.marker[i]]
        led = s.led[i][s.mask[i]]
        px = s.px[i][s.mask[i]][led >= 0]
        proj = cam.project(apply(s.T_cam_marker[i], m.leds[led[led >= 0]]))
        assert np.abs(px - proj).max() < 6 * s.noise_px[i] + 1e-9
        assert 0.3 - 0.05 < np.linalg.norm(s.T_cam_marker[i][:3, 3]) < 0.8 + 0.05
        # the view-frame rotation is the camera rotation seen from the view frame
        R = s.R_cam_view[i] @ s.R_view_marker[i]
        assert rotation_angle(R.T @ s.T_cam_marker[i][:3, :3]) < 1e-6


def test_marker_faces_the_camera_within_the_tilt_range(cam, markers):
    cfg = DatasetConfig(max_tilt=np.radians(40.0))
    s = marker_samples(markers, cam, np.random.default_rng(1), 400, config=cfg)
    s = s.subset(s.marker >= 0)
    n_cam = s.T_cam_marker[:, :3, 2]
    centre = s.T_cam_marker[:, :3, 3]
    los = -centre / np.linalg.norm(centre, axis=1, keepdims=True)
    tilt = np.degrees(np.arccos(np.sum(n_cam * los, axis=1)))
    assert tilt.max() < 40.0 + 3.0  # the LED centroid, not the origin, is on the ray
    assert tilt.mean() > 15.0


def test_fig9_grid_has_1_degree_steps_about_each_axis():
    cfg = DatasetConfig()
    G = grid_rotations(cfg)
    assert len(G) == 121 + 121 + 360
    steps = [np.degrees(rotation_angle(G[k].T @ G[k + 1])) for k in range(0, 120)]
    assert np.allclose(steps, 1.0)
    assert np.allclose(G[60], np.eye(3))  # Rx = 0


def test_random_rotations_tilt_bound():
    R = random_rotations(np.random.default_rng(2), 2000, np.radians(60.0))
    tilt = np.degrees(np.arccos(R[:, 2, 2]))
    assert tilt.max() <= 60.0 + 1e-9 and np.percentile(tilt, 50) > 30.0


def test_forced_hidden_and_strays(cam, markers):
    rng = np.random.default_rng(3)
    s = marker_samples(markers, cam, rng, 300, hidden=1, strays=0)
    assert np.all(s.n_hidden >= 1) and np.all(s.cls < 3)
    assert np.all((s.slot == 15) == ((s.led < 0) & s.mask))
    s = marker_samples(markers, cam, rng, 300, hidden=0, strays=2)
    # a marker plus strays is an inexact set: labelled unknown, but its marker and pose kept
    n_strays = ((s.led < 0) & s.mask).sum(1)
    assert np.mean(n_strays == 2) > 0.8  # (strays falling outside the image are dropped)
    assert np.all(s.marker >= 0)
    assert np.all((s.cls == 3) == (n_strays > 0))
    assert np.all(s.cls[n_strays == 0] == s.marker[n_strays == 0])


def test_stray_clusters_are_unknown(cam, markers):
    s = stray_samples(markers, cam, np.random.default_rng(4), 200)
    assert np.all(s.cls == 3) and np.all(s.marker == -1)
    assert np.all(s.slot[s.mask] == 15) and np.all(s.mask.sum(1) >= 3)


def test_training_set_is_deterministic(cam, markers):
    a = training_set(markers, cam, 500, seed=7)
    b = training_set(markers, cam, 500, seed=7)
    c = training_set(markers, cam, 500, seed=8)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a.q, c.q)
    counts = np.bincount(a.cls, minlength=4)
    assert counts[:3].min() > 0.2 * len(a) and counts[3] > 0.1 * len(a)


def test_config_errors(cam, markers):
    with pytest.raises(InputError, match="distance_range"):
        DatasetConfig(distance_range=(0.5, 0.3))
    with pytest.raises(InputError, match="hidden_probs"):
        DatasetConfig(hidden_probs=(0.5, 0.5, 0.5))
    with pytest.raises(InputError, match="kind"):
        marker_samples(markers, cam, np.random.default_rng(0), 10, kind="spiral")
