"""Pose sources: the tracker over a frame source yields one PoseFrame per frame, then ends."""

from __future__ import annotations

import numpy as np

from navigation.markers.geometry import default_markers
from navigation.sim.camera import SimulatedSource, SimulatedStereoCamera
from navigation.sim.scene import DEFAULT_ROLES, SimScene
from navigation.tracking.pose_source import PoseFrame, PoseSource, TrackerPoseSource
from navigation.tracking.tracker import Tracker
from navigation.vision.camera import bumblebee2
from planning.se3 import rotation_distance


def _source(n, keep=False):
    markers = default_markers()
    rig = bumblebee2()
    scene = SimScene({m.name: m for m in markers}, DEFAULT_ROLES)
    frames = SimulatedSource(SimulatedStereoCamera(rig, seed=2), scene, n, 48.0, stray=1)
    return TrackerPoseSource(frames, Tracker(rig, markers), keep_frames=keep), scene


def test_tracker_pose_source_yields_tracked_poses_then_ends():
    src, scene = _source(4, keep=True)
    with src:
        got = list(src)
    assert [pf.index for pf in got] == [0, 1, 2, 3]
    assert src.read() is None
    for pf in got:
        assert isinstance(pf, PoseFrame) and pf.frame is not None
        assert pf.timestamp == pf.frame.timestamp == pf.index / 48.0
        assert set(pf.poses) == {"T", "L", "Seven"}
        assert pf.extra.points.shape[1] == 3  # the triangulated points
        for role, name in DEFAULT_ROLES.items():
            pose = pf.poses[name]
            assert pose.has_pose and pose.timestamp == pf.timestamp
            truth = scene.pose(role, pf.timestamp)
            assert np.linalg.norm(pose.T_cam_marker[:3, 3] - truth[:3, 3]) < 2e-3
            assert rotation_distance(pose.T_cam_marker, truth) < np.radians(2.0)


def test_frames_are_not_kept_by_default_and_base_iterates():
    src, _ = _source(2)
    assert all(pf.frame is None for pf in src)

    class Two(PoseSource):
        def __init__(self):
            self.n = 0
            self.closed = False

        def read(self):
            self.n += 1
            return PoseFrame(float(self.n), {}, self.n) if self.n <= 2 else None

        def close(self):
            self.closed = True

    with Two() as two:
        assert [pf.timestamp for pf in two] == [1.0, 2.0]
    assert two.closed
