"""OpenIGTLink server over loopback: pyigtl clients, stalled and vanished clients, bad addresses."""

from __future__ import annotations

import json
import socket
import time

import numpy as np
import pytest

pyigtl = pytest.importorskip("pyigtl", reason="test extra: pyigtl")

from navigation.markers.pose import MarkerPose, MarkerStatus  # noqa: E402
from navigation.tracking.igtl_messages import string_message, tracking_messages  # noqa: E402
from navigation.tracking.igtl_server import IGTLServer  # noqa: E402
from planning.errors import InputError, NetworkError  # noqa: E402
from planning.se3 import invert, random_transform  # noqa: E402

ROLES = {"tool": "T", "patient": "L", "digitizer": "Seven"}


def _wait(client, name, timeout=5.0, predicate=lambda m: True):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        msg = client.wait_for_message(name, timeout=0.05)
        if msg is not None and predicate(msg):
            return msg
    raise AssertionError(f"no {name} message within {timeout} s")


def _mm(T):
    M = np.array(T, float)
    M[:3, 3] *= 1000.0
    return M


@pytest.fixture
def server():
    srv = IGTLServer(port=0, stall_timeout=0.5, max_queue=4)
    yield srv
    srv.close()


def test_binds_loopback_by_default(server):
    assert server.address[0] == "127.0.0.1" and server.address[1] > 0


def test_client_receives_transforms_in_mm_and_status(server):
    rng = np.random.default_rng(3)
    T_cam_tool = random_transform(rng, max_translation=0.1)
    T_cam_tool[:3, 3] += (0, 0, 0.5)
    T_cam_ref = random_transform(rng, max_translation=0.1)
    T_cam_ref[:3, 3] += (0, 0, 0.5)
    T_tool_tip = random_transform(rng, max_translation=0.1)
    T_path_tip = random_transform(rng, max_translation=0.02)
    poses = {
        "T": MarkerPose("T", MarkerStatus.OK, T_cam_tool),
        "L": MarkerPose("L", MarkerStatus.PARTIAL, T_cam_ref),
        "Seven": MarkerPose.missing("Seven"),
    }
    guidance = {"status": "valid", "lateral_mm": 0.4, "angle_deg": 1.5}
    client = pyigtl.OpenIGTLinkClient("127.0.0.1", server.address[1])
    try:
        assert server.wait_for_client(5.0)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:  # stream at "tracking rate" until the client has it all
            msgs = tracking_messages(
                poses,
                ROLES,
                time.time(),
                T_tool_tip=T_tool_tip,
                T_path_tip=T_path_tip,
                guidance=guidance,
            )
            server.send(msgs)
            time.sleep(0.01)
        expected = {
            "ToolToCamera": T_cam_tool,
            "PatientToCamera": T_cam_ref,
            "ToolToReference": invert(T_cam_ref) @ T_cam_tool,
            "TipToReference": invert(T_cam_ref) @ T_cam_tool @ T_tool_tip,
            "TipToTool": T_tool_tip,
            "TipToPath": T_path_tip,
        }
        for name, T in expected.items():
            msg = _wait(client, name)
            assert msg.message_type == "TRANSFORM"
            np.testing.assert_allclose(msg.matrix, _mm(T), atol=2e-4)  # float32 on the wire
        assert _wait(client, "ToolStatus").string == "ok"
        assert _wait(client, "PatientStatus").string == "partial"
        assert _wait(client, "DigitizerStatus").string == "missing"
        assert _wait(client, "GuidanceStatus").string == "valid"
        assert json.loads(_wait(client, "Guidance").string) == guidance
        # a missing marker never gets a transform
        assert client.wait_for_message("DigitizerToCamera", timeout=0.2) is None
        assert client.wait_for_message("DigitizerToReference", timeout=0.05) is None
    finally:
        client.stop()


def test_stalled_and_vanished_clients_never_block_the_loop(server):
    stalled = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled.connect(server.address)  # ... and never reads
    good = pyigtl.OpenIGTLinkClient("127.0.0.1", server.address[1])
    try:
        end = time.monotonic() + 5.0
        while server.clients < 2 and time.monotonic() < end:
            time.sleep(0.01)
        assert server.clients == 2
        payload = "x" * 60000  # big batches fill the stalled client's socket buffers fast
        worst = 0.0
        seq = 0
        end = time.monotonic() + 8.0
        while server.stats.clients_stalled == 0 and time.monotonic() < end:
            t0 = time.perf_counter()
            server.send(
                [
                    string_message("Bulk", payload, time.time()),
                    string_message("Seq", str(seq), time.time()),
                ]
            )
            worst = max(worst, time.perf_counter() - t0)
            seq += 1
            time.sleep(0.002)
        stats = server.stats
        assert stats.clients_stalled == 1, "the stalled client was not disconnected"
        assert stats.dropped > 0  # its queue overflowed instead of blocking send()
        assert worst < 0.2, f"send() blocked for {worst * 1000:.1f} ms"
        assert server.clients == 1
        # the well-behaved client keeps receiving up to the latest frame
        last = str(seq - 1)
        server.send([string_message("Seq", last, time.time())])
        _wait(good, "Seq", predicate=lambda m: m.string == last)
        # now the good client vanishes; sending stays non-blocking and the server notices
        good.stop()
        end = time.monotonic() + 5.0
        while server.clients and time.monotonic() < end:
            t0 = time.perf_counter()
            server.send([string_message("Seq", "after", time.time())])
            worst = max(worst, time.perf_counter() - t0)
            time.sleep(0.01)
        assert server.clients == 0 and worst < 0.2
        assert server.send([string_message("Seq", "nobody", time.time())]) == 0
    finally:
        good.stop()
        stalled.close()


def test_port_in_use_is_a_one_line_error(server):
    with pytest.raises(
        NetworkError, match=rf"port {server.address[1]} on 127.0.0.1 is already in use"
    ):
        IGTLServer(port=server.address[1])
    blocker = socket.socket()
    blocker.bind(("127.0.0.1", 0))
    blocker.listen(1)
    try:
        with pytest.raises(NetworkError, match=r"already in use") as err:
            IGTLServer(port=blocker.getsockname()[1])
        assert "\n" not in str(err.value)
    finally:
        blocker.close()


def test_bad_addresses_are_one_line_errors():
    with pytest.raises(NetworkError, match=r"host: cannot resolve 'no-such-host.invalid'"):
        IGTLServer("no-such-host.invalid", 0)
    with pytest.raises(NetworkError, match=r"192.0.2.1:0: not an address of this machine"):
        IGTLServer("192.0.2.1", 0)  # TEST-NET-1: never local
    with pytest.raises(InputError, match=r"port: got 70000"):
        IGTLServer(port=70000)
    with pytest.raises(InputError, match=r"stall_timeout"):
        IGTLServer(port=0, stall_timeout=0)


def test_streamed_matrices_match_the_trackers_own_results(server):
    """The simulated scene, tracked image by image, streamed frame by frame to a client."""
    from navigation.sim.scene import simulated_pose_source

    source = simulated_pose_source(ROLES, n_frames=6, stray=2, seed=5)
    client = pyigtl.OpenIGTLinkClient("127.0.0.1", server.address[1])
    try:
        assert server.wait_for_client(5.0)
        checked = 0
        for k, pf in enumerate(source):
            stamp = 1.7e9 + k  # distinct per frame: tells which frame a message belongs to
            server.send(tracking_messages(pf.poses, ROLES, stamp))
            T_cam_tool = pf.poses["T"].T_cam_marker
            T_cam_ref = pf.poses["L"].T_cam_marker
            assert pf.poses["T"].has_pose and pf.poses["L"].has_pose
            same = lambda m, s=stamp: abs(m.timestamp - s) < 1e-3  # noqa: E731
            got = {
                n: _wait(client, n, predicate=same)
                for n in ("ToolToReference", "ToolToCamera", "PatientToCamera", "ToolStatus")
            }
            np.testing.assert_allclose(
                got["ToolToReference"].matrix, _mm(invert(T_cam_ref) @ T_cam_tool), atol=2e-4
            )
            np.testing.assert_allclose(got["ToolToCamera"].matrix, _mm(T_cam_tool), atol=2e-4)
            np.testing.assert_allclose(got["PatientToCamera"].matrix, _mm(T_cam_ref), atol=2e-4)
            assert got["ToolStatus"].string == pf.poses["T"].status.value
            checked += 1
        assert checked == 6
    finally:
        client.stop()
        source.close()


def test_the_tip_covariance_reaches_a_client_in_full_and_as_the_95_ellipsoid(server):
    """End to end: a pyigtl client gets the covariance (mm²) as JSON and the 95 % ellipsoid as
    an affine transform whose linear part L satisfies L Lᵀ = χ²₃ Σ."""
    from navigation.guidance.uncertainty import CHI2_95, TipUncertainty

    A = np.array([[0.2, 0.05, 0.0], [0.0, 0.15, 0.02], [0.01, 0.0, 0.3]]) * 1e-3
    cov = A @ A.T  # [m²]
    unc = TipUncertainty(cov, {})
    T_path_tip = np.eye(4)
    T_path_tip[:3, 3] = (0.4e-3, -0.2e-3, 3.0e-3)
    poses = {"T": MarkerPose.missing("T"), "L": MarkerPose.missing("L")}
    client = pyigtl.OpenIGTLinkClient("127.0.0.1", server.address[1])
    try:
        assert server.wait_for_client(5.0)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            server.send(
                tracking_messages(
                    poses, ROLES, time.time(), T_path_tip=T_path_tip, tip_covariance=cov
                )
            )
            time.sleep(0.01)
        data = json.loads(_wait(client, "TipCovariance").string)
        assert data["frame"] == "Path" and data["unit"] == "mm2"
        np.testing.assert_allclose(data["covariance"], cov * 1e6, rtol=1e-9)
        assert data["lateral_95_mm"] == pytest.approx(unc.lateral_95 * 1e3, rel=1e-9)
        assert data["depth_95_mm"] == pytest.approx(unc.depth_95 * 1e3, rel=1e-9)
        assert data["rms_mm"] == pytest.approx(unc.rms * 1e3, rel=1e-9)
        M = _wait(client, "TipUncertaintyToPath").matrix
        L = np.asarray(M)[:3, :3]
        np.testing.assert_allclose(L @ L.T, CHI2_95[3] * cov * 1e6, rtol=1e-4, atol=1e-9)
        np.testing.assert_allclose(np.asarray(M)[:3, 3], T_path_tip[:3, 3] * 1e3, atol=1e-5)
    finally:
        client.stop()


def test_a_bad_tip_covariance_is_refused():
    from navigation.tracking.igtl_messages import uncertainty_messages

    with pytest.raises(InputError, match=r"tip_covariance.*symmetric"):
        uncertainty_messages(np.array([[1.0, 2.0, 0], [0, 1, 0], [0, 0, 1]]) * 1e-6, 0.0)
    with pytest.raises(InputError, match=r"tip_covariance.*positive semi-definite"):
        uncertainty_messages(-np.eye(3) * 1e-6, 0.0)
