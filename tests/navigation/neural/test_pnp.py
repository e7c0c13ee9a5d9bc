"""Perspective-n-Point: exact and noisy poses, facing and degenerate inputs, stated accuracy."""

import numpy as np
import pytest

from navigation.markers.geometry import default_markers
from navigation.neural.dataset import marker_samples
from navigation.neural.pnp import MonocularConfig, rotation_error_axes, solve_pnp
from navigation.vision.camera import bumblebee2
from planning.errors import InputError
from planning.se3 import apply, from_rotvec, rotation_angle


@pytest.fixture(scope="module")
def cam():
    return bumblebee2().left


def _pose(rotvec, t):
    return from_rotvec(np.asarray(rotvec, float), np.asarray(t, float))


def test_exact_correspondences_give_the_exact_pose(cam):
    m = default_markers()[1]  # L
    T = _pose([np.pi - 0.4, 0.3, 0.2], [0.03, -0.02, 0.55])
    px = cam.project(apply(T, m.leds))
    sol = solve_pnp(cam, px, m.leds, m.normal)
    assert sol is not None
    assert rotation_angle(sol.T_camera_marker[:3, :3].T @ T[:3, :3]) < 1e-5
    assert np.linalg.norm(sol.T_camera_marker[:3, 3] - T[:3, 3]) < 1e-7
    assert sol.reproj_rms_px < 1e-6
    # the planar flip is resolved by perspective: the other IPPE solution costs much more
    assert sol.alternative_ratio > 10


def test_facing_rule_rejects_the_pose_seen_from_behind(cam):
    m = default_markers()[0]
    T = _pose([np.pi - 0.2, 0.0, 0.0], [0.0, 0.0, 0.5])  # facing the camera
    px = cam.project(apply(T, m.leds))
    back = -np.asarray(m.normal)  # pretend the LEDs shine the other way
    assert solve_pnp(cam, px, m.leds, back) is None
    assert solve_pnp(cam, px, m.leds, m.normal) is not None


def test_degenerate_inputs(cam):
    L = default_markers()[1]
    T = _pose([np.pi, 0.1, 0.0], [0.0, 0.0, 0.5])
    line = L.leds[:4]  # L's column: four collinear LEDs
    assert solve_pnp(cam, cam.project(apply(T, line)), line, L.normal) is None
    three = L.leds[[0, 3, 4]]
    assert solve_pnp(cam, cam.project(apply(T, three)), three, L.normal) is None  # min_leds 4
    with pytest.raises(InputError, match="min_leds"):
        MonocularConfig(min_leds=2)
    with pytest.raises(InputError, match="max_reproj_px"):
        MonocularConfig(max_reproj_px=0.0)


def test_pose_error_with_noise_matches_the_stated_accuracy(cam):
    """0.1 px centroid noise, true correspondences, 4–5 LEDs, 0.3–0.8 m, tilt ≤ 60°.

    The errors are dominated by depth (along the line of sight); the estimate's
    ``depth_sigma`` predicts them (normalised errors ≈ N(0, 1))."""
    markers = default_markers()
    rng = np.random.default_rng(11)
    s = marker_samples(markers, cam, rng, 400, strays=0, hidden=None)
    s = s.subset((s.marker >= 0) & ~s.congruent & (s.n_hidden <= 1))
    pos, depth, z_score, rot = [], [], [], []
    for i in range(len(s)):
        m = markers[s.marker[i]]
        sel = s.mask[i] & (s.led[i] >= 0)
        px = s.px[i][sel]
        px = (
            px
            + rng.normal(scale=0.1, size=px.shape)
            - (s.px[i][sel] - cam.project(apply(s.T_cam_marker[i], m.leds[s.led[i][sel]])))
        )  # exactly 0.1 px noise
        sol = solve_pnp(cam, px, m.leds[s.led[i][sel]], m.normal)
        if sol is None:
            continue
        T = s.T_cam_marker[i]
        d = sol.T_camera_marker[:3, 3] - T[:3, 3]
        u = T[:3, 3] / np.linalg.norm(T[:3, 3])
        pos.append(np.linalg.norm(d))
        depth.append(abs(d @ u))
        z_score.append(abs(d @ u) / sol.depth_sigma)
        rot.append(rotation_angle(sol.T_camera_marker[:3, :3].T @ T[:3, :3]))
    assert len(pos) > 0.95 * len(s)
    pos_mm = 1e3 * np.asarray(pos)
    print(
        f"monocular PnP, 0.1 px: position error median {np.median(pos_mm):.3f} mm, "
        f"p95 {np.percentile(pos_mm, 95):.3f} mm; rotation median "
        f"{np.degrees(np.median(rot)):.3f}°, p95 {np.degrees(np.percentile(rot, 95)):.3f}°"
    )
    assert np.median(pos_mm) < 1.5 and np.percentile(pos_mm, 95) < 6.0
    assert np.degrees(np.median(rot)) < 0.5
    assert np.median(depth) / np.median(pos) > 0.9  # the error is along the line of sight
    assert 0.4 < np.median(z_score) < 1.0  # |N(0,1)| has median 0.674


def test_rotation_error_axes():
    R = from_rotvec([0.0, 0.0, 0.1])[:3, :3]
    e = rotation_error_axes(np.eye(3), R)
    assert np.allclose(e, [0, 0, 0.1])
