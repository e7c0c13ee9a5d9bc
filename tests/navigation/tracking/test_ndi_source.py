"""NDI pose source: scikit-surgerynditracker's dummy tracker, and a scripted tracker for poses."""

from __future__ import annotations

import builtins
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from navigation.markers.pose import MarkerStatus
from navigation.tracking.ndi_source import NDIPoseSource, ndi_matrix_to_pose
from planning.errors import DeviceError, FileAccessError, InputError, TransformError
from planning.se3 import random_transform


def _roms(tmp_path, *names):
    paths = []
    for n in names:
        p = tmp_path / f"{n}.rom"
        p.write_bytes(b"\x00" * 16)  # the dummy only checks that the file exists
        paths.append(str(p))
    return paths


def test_dummy_tracker_reports_every_tool_missing(tmp_path):
    cfg = {"tracker type": "dummy", "romfiles": _roms(tmp_path, "handpiece", "reference")}
    with NDIPoseSource(cfg, max_frames=3) as src:
        assert src.names == ["handpiece", "reference"]
        frames = list(src)
    assert len(frames) == 3
    for i, pf in enumerate(frames):
        assert pf.index == i and math.isfinite(pf.timestamp)
        assert set(pf.poses) == {"handpiece", "reference"}
        for pose in pf.poses.values():
            assert pose.status is MarkerStatus.MISSING and pose.T_cam_marker is None


class ScriptedTracker:
    """The NDITracker interface, replaying known poses in mm like a real Polaris."""

    def __init__(self, matrices_mm, qualities, quaternions=False):
        self.matrices_mm, self.qualities, self.quaternions = matrices_mm, qualities, quaternions
        self.started = self.closed = False
        self.k = 0

    def get_tool_descriptions(self):
        return [1, 2], ["tool.rom", "ref.rom"]

    def start_tracking(self):
        self.started = True

    def stop_tracking(self):
        self.started = False

    def close(self):
        self.closed = True

    def get_frame(self):
        mats, quals = self.matrices_mm[self.k], self.qualities[self.k]
        self.k += 1
        out = []
        for M in mats:
            if self.quaternions and np.all(np.isfinite(M)):
                q = Rotation.from_matrix(M[:3, :3]).as_quat()  # x y z w
                out.append(np.array([[q[3], q[0], q[1], q[2], *M[:3, 3]]]))
            elif self.quaternions:
                out.append(np.full((1, 7), np.nan))
            else:
                out.append(M)
        return [1, 2], [100.0 + self.k] * 2, [self.k] * 2, out, quals


@pytest.mark.parametrize("quaternions", [False, True])
def test_scripted_poses_come_back_in_metres_with_status(quaternions):
    rng = np.random.default_rng(11)
    truth = [[random_transform(rng, max_translation=0.3) for _ in range(2)] for _ in range(4)]
    mats = []
    for pair in truth:
        row = []
        for T in pair:
            M = T.copy()
            M[:3, 3] *= 1000.0
            row.append(M)
        mats.append(row)
    mats[2][1] = np.full((4, 4), np.nan)  # reference hidden in frame 2
    quals = [[0.12, 0.2], [0.15, 0.9], [0.1, math.nan], [0.3, 0.2]]
    tracker = ScriptedTracker(mats, quals, quaternions)
    src = NDIPoseSource(tracker=tracker, max_rms=0.5e-3, max_frames=4)
    assert tracker.started and src.names == ["tool", "ref"]
    frames = list(src)
    src.close()
    assert tracker.closed and not tracker.started
    for k, pf in enumerate(frames):
        assert pf.timestamp == 101.0 + k
        for j, name in enumerate(["tool", "ref"]):
            pose = pf.poses[name]
            if k == 2 and j == 1:
                assert pose.status is MarkerStatus.MISSING and not pose.has_pose
                continue
            np.testing.assert_allclose(pose.T_cam_marker, truth[k][j], atol=1e-9)
            assert pose.rms == pytest.approx(quals[k][j] / 1000.0)
            want = MarkerStatus.PARTIAL if quals[k][j] > 0.5 else MarkerStatus.OK
            assert pose.status is want


def test_bad_matrices_and_names_are_refused():
    with pytest.raises(TransformError, match=r"NDI tool 'x'.*4×4 or 1×7"):
        ndi_matrix_to_pose("x", np.zeros((3, 3)), 0.1, 0.0)
    M = np.eye(4)
    M[0, 0] = 2.0
    with pytest.raises(TransformError, match=r"NDI tool 'x'.*rotation"):
        ndi_matrix_to_pose("x", M, 0.1, 0.0)
    tracker = ScriptedTracker([], [])
    with pytest.raises(InputError, match=r"names: got 1 names, expected one per NDI tool"):
        NDIPoseSource(tracker=tracker, names=["only"])
    with pytest.raises(InputError, match=r"distinct tool names"):
        NDIPoseSource(tracker=tracker, names=["a", "a"])
    with pytest.raises(InputError, match=r"max_rms"):
        NDIPoseSource(tracker=tracker, max_rms=-1.0)


def test_missing_rom_and_bad_config(tmp_path):
    with pytest.raises(FileAccessError, match=r"romfiles: got .*none.rom"):
        NDIPoseSource({"tracker type": "dummy", "romfiles": [str(tmp_path / "none.rom")]})
    with pytest.raises(InputError, match=r"config: .*Supported trackers"):
        NDIPoseSource({"tracker type": "optotrak"})


def test_missing_package_gives_install_hint(monkeypatch):
    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name.startswith("sksurgerynditracker"):
            err = ModuleNotFoundError("No module named 'ndicapy'")
            err.name = "ndicapy"
            raise err
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(
        DeviceError, match=r"missing module 'ndicapy'.*pip install scikit-surgerynditracker"
    ):
        NDIPoseSource({"tracker type": "dummy"})
