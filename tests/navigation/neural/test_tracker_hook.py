"""The tracker's ``recognizer="neural"`` and ``monocular`` options (shipped weights)."""

import numpy as np
import pytest

pytest.importorskip("torch")

from navigation.markers.geometry import default_markers
from navigation.markers.pose import MarkerStatus
from navigation.sim.camera import SimulatedStereoCamera
from navigation.tracking.tracker import Tracker, TrackerConfig
from navigation.vision.camera import bumblebee2
from planning.errors import InputError
from planning.se3 import from_rotvec


def _frame(sim, occluded_right=()):
    leds, normals, occ = [], [], []
    for k, m in enumerate(default_markers()):
        T = from_rotvec([np.pi - 0.25, 0.2 * (k - 1), 0.4 * k], [0.06 + (k - 1) * 0.09, 0.01, 0.55])
        leds.append(m.leds @ T[:3, :3].T + T[:3, 3])
        normals.append(np.tile(T[:3, :3] @ m.normal, (5, 1)))
        o = np.zeros((5, 2), bool)
        o[:, 1] = m.name in occluded_right
        occ.append(o)
    return sim.render(np.concatenate(leds), np.concatenate(normals), np.concatenate(occ), stray=1)


def test_neural_tracker_agrees_with_geometric():
    rig = bumblebee2()
    frame = _frame(SimulatedStereoCamera(rig, seed=1))
    geo = Tracker(rig).process(frame)
    nn = Tracker(rig, config=TrackerConfig(recognizer="neural")).process(frame)
    for name in ("T", "L", "Seven"):
        assert nn.markers[name].status is MarkerStatus.OK
        assert np.allclose(nn.markers[name].T_cam_marker, geo.markers[name].T_cam_marker, atol=1e-6)
        assert len(nn.point_index[name]) == 5


def test_monocular_fallback_in_the_tracker():
    rig = bumblebee2()
    frame = _frame(SimulatedStereoCamera(rig, seed=2), occluded_right=("L",))
    plain = Tracker(rig).process(frame)
    assert not plain.markers["L"].has_pose
    for rec in ("geometric", "neural"):
        res = Tracker(rig, config=TrackerConfig(recognizer=rec, monocular=True)).process(frame)
        assert res.markers["T"].status is MarkerStatus.OK
        assert res.markers["L"].status is MarkerStatus.MONOCULAR
        err = np.linalg.norm(
            res.markers["L"].T_cam_marker[:3, 3] - plain.markers["T"].T_cam_marker[:3, 3]
        )
        assert 0.08 < err < 0.10  # L sits 9 cm beside T


def test_bad_recognizer_name():
    with pytest.raises(InputError, match="recognizer"):
        TrackerConfig(recognizer="magic")
