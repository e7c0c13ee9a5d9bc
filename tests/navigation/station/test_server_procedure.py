"""The server's procedure hook without a browser or simulator: synthetic frames of the
patient marker, two WebSocket clients.  Each gets the procedure's state on connect; a good
event's progress reaches both, a bad event's error only its sender; the frames complete a
step and both hear of it; acks and other messages are left alone."""

from __future__ import annotations

import asyncio
import json
import threading

import aiohttp
import numpy as np
import pytest

from navigation.markers.geometry import default_marker
from navigation.markers.pose import MarkerPose
from navigation.station.procedure import StationProcedure
from navigation.station.server import StationServer
from navigation.station.state import StationState
from navigation.tracking.pose_source import PoseFrame
from planning import se3
from planning.case import Case
from planning.phantom import make_phantom

NAMES = {"patient": "L", "digitizer": "Seven", "tool": "T"}
T_PATIENT = se3.make_transform(None, [0.0, 0.0, 0.5])


class Feed:
    """The patient marker in view at 100 Hz of source time, forever."""

    def __init__(self) -> None:
        self.k = 0
        self.closed = threading.Event()

    def read(self) -> PoseFrame:
        t = self.k / 100.0
        self.k += 1
        poses = {"L": MarkerPose.from_matrix("L", T_PATIENT, t), "T": MarkerPose.missing("T", t)}
        return PoseFrame(t, poses, self.k, None, {"step": "test"})

    def close(self) -> None:
        self.closed.set()


@pytest.fixture
def station(tmp_path):
    case = Case.create(tmp_path / "case", plan=make_phantom().plan)
    proc = StationProcedure(case, {r: default_marker(n) for r, n in NAMES.items()})
    roles = {"tool": "T", "patient": "L"}
    srv = StationServer(StationState(roles), Feed(), None, port=0, paced=True, procedure=proc)
    srv.start()
    yield srv, case
    srv.close()


class Client:
    def __init__(self, ws) -> None:
        self.ws, self.seen = ws, []

    async def until(self, cond, timeout: float = 30.0) -> dict:
        async def loop():
            while True:
                msg = json.loads((await self.ws.receive()).data)
                if msg["type"] == "frame":
                    await self.ws.send_str(json.dumps({"type": "ack", "seq": msg["seq"]}))
                    continue
                self.seen.append(msg)
                if cond(msg):
                    return msg

        return await asyncio.wait_for(loop(), timeout)

    async def send(self, **msg) -> None:
        await self.ws.send_str(json.dumps(msg))


def _run(station, body) -> None:
    host, port = station[0].address

    async def main():
        async with aiohttp.ClientSession() as s:
            async with s.ws_connect(f"http://{host}:{port}/ws") as a:
                async with s.ws_connect(f"http://{host}:{port}/ws") as b:
                    await body(Client(a), Client(b))

    asyncio.run(main())


def test_events_and_frames_reach_every_client_and_errors_the_sender(station) -> None:
    srv, case = station

    async def body(a: Client, b: Client) -> None:
        for c in (a, b):  # the state on connect
            first = await c.until(lambda m: m["type"] == "procedure")
            assert first["next"] == "install_patient_marker" and first["active"] is None
        await a.send(type="CapturePLM", name="PLM9")
        err = await a.until(lambda m: m["type"] == "procedure_error")
        assert err["event"] == "CapturePLM" and "fiducial: got PLM9" in err["error"]
        await a.send(type="InstallPatientMarker", mount="clamp C")
        for c in (a, b):
            m = await c.until(lambda m: m.get("done") == "install_patient_marker")
            assert m["results"]["install_patient_marker"]["mount"] == "clamp C"
        await b.send(type="EnterPatient", patient={"patient_id": "PID-1"})
        await a.until(lambda m: m.get("done") == "patient_information")
        await b.send(type="RecogniseMarker", role="patient")
        for c in (a, b):  # completed by the frames of the tracking loop
            m = await c.until(lambda m: m.get("done") == "recognise_patient_marker")
            assert m["results"]["recognise_patient_marker"]["marker"] == "L"
        assert not any(m["type"] == "procedure_error" for m in b.seen)

    _run(station, body)
    again = Case.open(case.directory)
    assert again.result("install_patient_marker")["mount"] == "clamp C"
    pos = again.result("recognise_patient_marker")["position_mm"]
    assert np.allclose(pos, [0.0, 0.0, 500.0])
    assert srv.error is None and srv.stats.frames > 0
