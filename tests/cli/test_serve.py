"""``dentnav serve``: stream the simulated scene to a loopback client, record, replay, errors."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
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
            ["serve", "--port", str(port), "--frames", "24", "--wait-client", "5",
             "--record", str(rec), "--json"]
        )  # fmt: skip
        out = capsys.readouterr()
        assert rc == 0, out.err
        summary = json.loads(out.out)
        assert summary["host"] == "127.0.0.1" and summary["port"] == port
        assert summary["clients_accepted"] == 1 and summary["batches_sent"] == summary["frames"]
        assert summary["frames"] == 24
        assert summary["record"]["records"] == 24 and summary["record"]["dropped"] == 0
        assert summary["record"]["bytes"] / 24 < 12_000  # spots: ~5 kB a frame, raw 617 kB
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
    # re-tracking the recorded spots gives the live run's tracking, frame for frame
    rc = main(["serve", "--port", "0", "--source", "replay", str(rec), "--retrack", "--fast",
               "--json", "--record", str(tmp_path / "again.dnrec")])  # fmt: skip
    out = capsys.readouterr()
    assert rc == 0, out.err
    again = read_recording(tmp_path / "again.dnrec", strict=True)
    assert [r.data["markers"] for r in again] == [r.data["markers"] for r in records]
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


def test_serve_bad_flags_name_the_flag_the_value_and_the_choices(tmp_path, capsys):
    cases = [
        (
            ["--tool", "Nope"],
            "--tool: got Nope, expected one of T, L, Seven (the simulated markers)",
        ),
        (["--patient", "T"], "--patient: got T, expected a marker other than --tool's"),
        (["--port", "-1"], "--port: got -1, expected 0..65535"),
        (["--stray", "-1"], "--stray: got -1, expected 0..100 per image"),
        (["--seed", "-1"], "--seed: got -1, expected an integer ≥ 0"),
        (["--wait-client", "nan"], "--wait-client: got nan, expected a number of seconds ≥ 0"),
        (["--wait-client", "-1"], "--wait-client: got -1"),
        (["--frames", "0"], "--frames: got 0, expected a number of frames ≥ 1"),
        (["--rate", "0"], "--rate: got 0, expected a positive number [Hz]"),
        (["--source", "video", "a.avi", "b.avi", "--tool", "Nope"], "--rig: got None"),
    ]
    for flags, message in cases:
        assert main(["serve", "--port", "0", "--frames", "1", *flags]) == 2, flags
        err = capsys.readouterr().err
        assert err == f"dentnav: error: {err.removeprefix('dentnav: error: ')}"
        assert message in err and err.count("\n") == 1, (flags, err)
    # a replay: the roles are checked against the markers in the recording
    rec = tmp_path / "s.dnrec"
    assert main(["serve", "--port", "0", "--frames", "2", "--fast", "--record", str(rec)]) == 0
    capsys.readouterr()
    assert main(["serve", "--port", "0", "--source", "replay", str(rec), "--tool", "Nope"]) == 2
    err = capsys.readouterr().err
    assert "--tool: got Nope, expected one of " in err and "(the markers in the recording)" in err
    assert main(["serve", "--port", "0", "--record", str(rec)]) == 2
    assert "--record: got " in capsys.readouterr().err
    assert main(["serve", "--port", "0", "--record", str(tmp_path / "no" / "x.dnrec")]) == 2
    assert "expected a file in an existing directory" in capsys.readouterr().err
    assert main(["serve", "--source", "video", "0", "1", "--rig", str(tmp_path / "no.yaml")]) == 2
    assert "--rig: got " in capsys.readouterr().err
    poses = tmp_path / "poses.dnrec"
    assert main(["serve", "--port", "0", "--frames", "2", "--fast", "--no-frames",
                 "--record", str(poses)]) == 0  # fmt: skip
    capsys.readouterr()
    assert main(["serve", "--port", "0", "--source", "replay", str(poses), "--retrack"]) == 2
    assert "--retrack: got " in capsys.readouterr().err
    # legal but doubtful: a warning, and the run goes on
    assert main(["serve", "--port", "0", "--frames", "1", "--fast", "--retrack"]) == 0
    assert "warning: --retrack is used only with --source replay" in capsys.readouterr().err


def test_serve_without_pyigtl_names_the_extra(monkeypatch, capsys):
    from navigation.tracking import igtl_messages

    monkeypatch.setattr(igtl_messages, "pyigtl", None)
    assert main(["serve", "--port", "0", "--frames", "1"]) == 2
    err = capsys.readouterr().err
    assert "pip install 'dentnav[igtl]'" in err and err.count("\n") == 1


@pytest.mark.parametrize("fast", [False, True])
def test_serve_duration_is_wall_seconds(capsys, fast):
    """``--duration 1.0`` streams for about one wall second, paced or not (it used to mean
    one second of simulated time: 2.5 wall seconds when tracking ran below 48 Hz)."""
    t0 = time.monotonic()
    rc = main(
        ["serve", "--port", "0", "--duration", "1.0", "--json", *(["--fast"] if fast else [])]
    )
    wall = time.monotonic() - t0
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert 0.95 <= summary["duration_s"] <= 1.6 and wall < 1.6 + 2.0  # generous: a shared CI box
    assert summary["frames"] >= 5
    if not fast:
        assert summary["frames"] <= 49  # never ahead of the 48 Hz camera


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sigterm_prints_the_summary_as_ctrl_c_does(sig):
    proc = subprocess.Popen(
        [sys.executable, "-m", "dentnav", "serve", "--port", "0", "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    client = None
    try:
        banner = proc.stderr.readline()  # written once the server listens
        assert "OpenIGTLink on 127.0.0.1:" in banner, banner
        port = int(banner.split("127.0.0.1:", 1)[1].split()[0])
        # signal once a frame has been streamed, however slow a loaded machine is to get there
        client = pyigtl.OpenIGTLinkClient("127.0.0.1", port)
        assert client.wait_for_message("ToolStatus", timeout=60.0) is not None, "no frame"
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
    finally:
        if client is not None:
            client.stop()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "dentnav serve: interrupted" in err and "Traceback" not in err
    summary = json.loads(out)
    assert summary["frames"] >= 1 and summary["status_counts"]["T"]
    assert summary["clients_accepted"] == 1 and summary["batches_sent"] >= 1


def test_sigterm_as_interrupt_raises_keyboard_interrupt_and_restores_the_handler():
    import os

    from dentnav.cli._signals import sigterm_as_interrupt

    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt), sigterm_as_interrupt():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # interrupted long before
    assert signal.getsignal(signal.SIGTERM) is before
