"""Neural stereo identification and the monocular fallback on rendered frames (shipped weights)."""

import numpy as np
import pytest

pytest.importorskip("torch")

from navigation.markers.geometry import default_markers
from navigation.markers.identify.identifier import identify_markers
from navigation.markers.pose import MarkerStatus
from navigation.neural.identify import NeuralIdentifyConfig, identify_neural
from navigation.neural.monocular import monocular_fallback
from navigation.neural.recognizer import NeuralRecognizer
from navigation.sim.camera import SimulatedStereoCamera
from navigation.vision.blobs import detect_blobs
from navigation.vision.camera import bumblebee2
from navigation.vision.stereo import match_and_triangulate
from planning.errors import InputError
from planning.se3 import from_rotvec, rotation_angle


@pytest.fixture(scope="module")
def rec():
    return NeuralRecognizer.load()


@pytest.fixture(scope="module")
def rig():
    return bumblebee2()


def _scene(rng):
    """The three default markers side by side at 0.45–0.6 m, facing the camera, tilted."""
    markers = default_markers()
    poses = {}
    for k, m in enumerate(markers):
        tilt = rng.normal(scale=0.3, size=2)
        roll = rng.uniform(-np.pi, np.pi)
        T = from_rotvec(
            [np.pi, 0.0, 0.0],
            [0.06 + (k - 1) * 0.09, rng.uniform(-0.03, 0.03), rng.uniform(0.5, 0.6)],
        )
        T = T @ from_rotvec([tilt[0], tilt[1], 0.0]) @ from_rotvec([0.0, 0.0, roll])
        poses[m.name] = T
    return markers, poses


def _render(sim, markers, poses, rng, stray=2, occluded=None, noise=0.1):
    leds, normals, occ = [], [], []
    for m in markers:
        T = poses[m.name]
        leds.append(m.leds @ T[:3, :3].T + T[:3, 3])
        normals.append(np.tile(T[:3, :3] @ m.normal, (len(m.leds), 1)))
        occ.append(np.zeros((len(m.leds), 2), bool) if occluded is None else occluded[m.name])
    frame = sim.render(
        np.concatenate(leds), np.concatenate(normals), np.concatenate(occ), stray=stray
    )
    bl = detect_blobs(frame.left).centroids
    br = detect_blobs(frame.right).centroids
    bl = bl + rng.normal(scale=noise, size=bl.shape)
    br = br + rng.normal(scale=noise, size=br.shape)
    return bl, br


def test_three_markers_with_strays_agree_with_the_geometric_method(rec, rig):
    sim = SimulatedStereoCamera(rig, seed=3)
    rng = np.random.default_rng(3)
    hits = 0
    for _ in range(6):
        markers, poses = _scene(rng)
        bl, br = _render(sim, markers, poses, rng)
        pts = match_and_triangulate(rig, bl, br)
        res = identify_neural(rec, rig, bl, br, pts, config=NeuralIdentifyConfig(monocular=False))
        geo = {p.name: p for p in identify_markers(pts.points, markers)}
        for m in markers:
            p = res.poses[m.name]
            assert p.status is geo[m.name].status  # ok / partial / ambiguous alike
            if p.has_pose:
                hits += 1
                T = poses[m.name]
                assert np.linalg.norm(p.T_cam_marker[:3, 3] - T[:3, 3]) < 2e-3
                bound = 5.0 if p.status is MarkerStatus.OK else 15.0  # 4 LEDs, one nearly a line
                assert np.degrees(rotation_angle(p.T_cam_marker[:3, :3].T @ T[:3, :3])) < bound
                assert np.allclose(p.T_cam_marker, geo[m.name].T_cam_marker, atol=1e-6)
    assert hits >= 17  # of 18


def test_marker_hidden_from_the_right_camera_gets_a_monocular_pose(rec, rig):
    sim = SimulatedStereoCamera(rig, seed=5)
    rng = np.random.default_rng(5)
    found = 0
    for _ in range(5):
        markers, poses = _scene(rng)
        occ = {m.name: np.zeros((5, 2), bool) for m in markers}
        occ["L"][:, 1] = True  # the right camera does not see L at all
        bl, br = _render(sim, markers, poses, rng, stray=0, occluded=occ)
        pts = match_and_triangulate(rig, bl, br)
        res = identify_neural(rec, rig, bl, br, pts)
        assert res.poses["T"].status is MarkerStatus.OK
        assert res.poses["Seven"].status is MarkerStatus.OK
        p = res.poses["L"]
        assert p.status in (MarkerStatus.MONOCULAR, MarkerStatus.AMBIGUOUS, MarkerStatus.MISSING)
        if p.status is MarkerStatus.MONOCULAR:
            found += 1
            assert res.camera["L"] == "left"
            T = poses["L"]
            err = np.linalg.norm(p.T_cam_marker[:3, 3] - T[:3, 3])
            assert err < 5 * res.monocular["L"].solution.depth_sigma + 1e-3
        # the same through the fallback used with the geometric identification
        geo = {q.name: q for q in identify_markers(pts.points, markers)}
        assert not geo["L"].has_pose
        mono = monocular_fallback(rec, rig, bl, br, geo)
        assert set(mono) <= {"L"}
        if p.status is MarkerStatus.MONOCULAR:
            assert mono["L"].pose.status is MarkerStatus.MONOCULAR
            assert np.allclose(mono["L"].pose.T_cam_marker, p.T_cam_marker, atol=1e-9)
    assert found >= 4


def test_config_errors():
    with pytest.raises(InputError, match="max_rms"):
        NeuralIdentifyConfig(max_rms=0.0)
