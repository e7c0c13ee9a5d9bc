"""The camera in a worker process gives the same frames as in-process rendering."""

import numpy as np

from robot.sim.scene import RobotScene, SceneConfig


def test_worker_frames_equal_in_process_frames():
    poses = {}
    for worker in (False, True):
        with RobotScene(seed=9, config=SceneConfig(worker=worker)) as scene:
            w = scene.world
            out = []
            for _ in range(40):
                w.step(5)
                out.extend(scene.feed.poll(w.t, w.joint_state().q))
            poses[worker] = out
    a, b = poses[False], poses[True]
    assert len(a) == len(b) > 5
    for fa, fb in zip(a, b):
        assert fa.timestamp == fb.timestamp
        for role in ("tool", "patient"):
            pa, pb = fa.poses[role], fb.poses[role]
            assert pa.status == pb.status
            assert np.array_equal(pa.T_cam_marker, pb.T_cam_marker)
