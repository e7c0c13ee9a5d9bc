"""``dentnav serve``: stream the simulated scene to a loopback client, record, replay, errors."""

from __future__ import annotations

import json
import socket
from collections import Counter

import numpy as np
import pytest

from dentnav.cli import main
from dentnav.cli.serve import _guide, guidance_json
from navigation.markers.geometry import default_markers
from navigation.sim.scene import DEFAULT_ROLES, SimScene
from navigation.tracking.replay import read_recording
from planning.se3 import invert, to_mm

pyigtl = pytest.importorskip("pyigtl", reason="test extra: pyigtl")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_serve_streams_records_and_replays(tmp_path, capsys):
    port = _free_port()
    client = pyigtl.OpenIGTLinkClient("127.0.0.1", port)  # retries until the server is up
    rec = tmp_path / "s.dnrec"
    try:
        rc = main(
            ["serve", "--port", str(port), "--duration", "0.5", "--wait-client", "5",
             "--record", str(rec), "--json"]
        )  # fmt: skip
        out = capsys.readouterr()
        assert rc == 0, out.err
        summary = json.loads(out.out)
        assert summary["host"] == "127.0.0.1" and summary["port"] == port
        assert summary["clients_accepted"] == 1 and summary["batches_sent"] == summary["frames"]
        assert summary["frames"] == 24  # 0.5 s at 48 Hz
        assert summary["record"]["records"] == 24 and summary["record"]["dropped"] == 0
        assert summary["status_counts"]["T"].get("ok", 0) >= 20
        msg = client.wait_for_message("ToolToReference", timeout=2.0)
        tip_msg = client.wait_for_message("TipToPath", timeout=2.0)
        guid_msg = client.wait_for_message("Guidance", timeout=2.0)
        assert msg is not None and tip_msg is not None and guid_msg is not None
        assert summary["guidance_counts"].get("ok", 0) >= 20
    finally:
        client.stop()
    records = read_recording(rec, strict=True)
    assert len(records) == 24 and records[0].frame is not None
    # the last streamed ToolToReference is the recorded tracker result of a frame
    last = records[-1].markers
    want = invert(last["L"].T_cam_marker) @ last["T"].T_cam_marker
    want[:3, 3] *= 1000.0
    tracked = []
    for r in records:
        T = invert(r.markers["L"].T_cam_marker) @ r.markers["T"].T_cam_marker
        T[:3, 3] *= 1000.0
        tracked.append(T)
    assert min(np.abs(msg.matrix - T).max() for T in tracked) < 2e-4
    # TipToPath (paper eq. 1) and the guidance: recorded per frame, streamed, and close to the
    # simulation's ground truth
    scene = SimScene({m.name: m for m in default_markers()}, DEFAULT_ROLES)
    guide = _guide(scene.chain_info())
    tips, errors = [], []
    for r in records:
        g = guide.update(r.markers["L"], r.markers["T"], r.timestamp)
        assert r.data["guidance"] == pytest.approx(guidance_json(g), nan_ok=True)
        if g.valid:
            tips.append(to_mm(g.T_path_tip))
            truth = scene.T_path_tip(r.timestamp)
            errors.append(np.linalg.norm(g.T_path_tip[:3, 3] - truth[:3, 3]))
    assert min(np.abs(tip_msg.matrix - T).max() for T in tips) < 2e-4
    assert json.loads(guid_msg.string) in [r.data["guidance"] for r in records]
    assert len(errors) >= 20 and np.median(errors) < 0.5e-3  # tip position error [m]
    # replay the recording: same frames, recorded statuses
    rc = main(["serve", "--port", "0", "--source", "replay", str(rec), "--fast", "--json"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    replay = json.loads(out.out)
    assert replay["frames"] == 24 and replay["replay_problem"] is None
    assert replay["status_counts"] == summary["status_counts"]
    # a truncated recording replays up to its last good record and says so
    cut = tmp_path / "cut.dnrec"
    cut.write_bytes(rec.read_bytes()[: rec.stat().st_size // 2])
    with pytest.warns(UserWarning, match=r"last good record"):
        rc = main(["serve", "--port", "0", "--source", "replay", str(cut), "--fast", "--json"])
    out = capsys.readouterr()
    assert rc == 0
    partial = json.loads(out.out)
    assert 0 < partial["frames"] < 24 and "last good record" in partial["replay_problem"]


def test_serve_errors_are_one_line(tmp_path, capsys):
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    try:
        port = busy.getsockname()[1]
        assert main(["serve", "--port", str(port), "--duration", "0.1"]) == 2
        err = capsys.readouterr().err
        assert f"port {port} on 127.0.0.1 is already in use" in err and err.count("\n") == 1
    finally:
        busy.close()
    assert main(["serve", "--host", "192.0.2.1", "--port", "0", "--duration", "0.1"]) == 2
    assert "not an address of this machine" in capsys.readouterr().err
    assert main(["serve", "--source", "replay", str(tmp_path / "none.dnrec")]) == 2
    assert "expected an existing recording file" in capsys.readouterr().err
    assert main(["serve", "--source", "tape"]) == 2
    assert "expected sim, replay, video or ndi" in capsys.readouterr().err
    assert main(["serve", "--duration", "-1"]) == 2
    assert "--duration: got -1" in capsys.readouterr().err
    (tmp_path / "junk.dnrec").write_bytes(b"junk")
    assert main(["serve", "--source", "replay", str(tmp_path / "junk.dnrec")]) == 2
    assert "not a dentnav recording" in capsys.readouterr().err


def test_serve_tracks_two_video_files(tmp_path, capsys):
    """The video source end to end: simulated frames written as lossless videos, then served."""
    import cv2

    from navigation.sim.scene import simulated_pose_source
    from navigation.vision.camera import bumblebee2
    from navigation.vision.rig_io import save_rig

    save_rig(bumblebee2(), tmp_path / "rig.yaml")
    live = simulated_pose_source(DEFAULT_ROLES, n_frames=6, keep_frames=True, seed=3)
    writers = [
        cv2.VideoWriter(str(tmp_path / f"{side}.avi"), cv2.VideoWriter_fourcc(*"FFV1"), 48,
                        (640, 480), False)
        for side in ("left", "right")
    ]  # fmt: skip
    statuses = Counter()
    for pf in live:
        writers[0].write(pf.frame.left)
        writers[1].write(pf.frame.right)
        statuses.update(p.status.value for p in pf.poses.values())
    for w in writers:
        w.release()
    argv = ["serve", "--port", "0", "--fast", "--json", "--rig", str(tmp_path / "rig.yaml"),
            "--source", "video", str(tmp_path / "left.avi"), str(tmp_path / "right.avi")]  # fmt: skip
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == 6
    got = Counter()
    for per_marker in summary["status_counts"].values():
        got.update(per_marker)
    assert got == statuses  # lossless video → the same tracking as on the rendered frames
    assert main([*argv[:-1], str(tmp_path / "missing.avi")]) == 2
    assert "expected an existing video file" in capsys.readouterr().err
