"""The station server without a browser: hello then frames, several clients, slow clients
get the newest frame (no queue), the token and origin on a live server
(navigation.station.server; the checks themselves: test_access, test_clients)."""

from __future__ import annotations

import asyncio
import itertools
import json
import threading
import time

import aiohttp
import pytest

from navigation.markers.pose import MarkerPose
from navigation.station.schema import validate_message
from navigation.station.server import WINDOW, StationServer
from navigation.station.state import StationState
from navigation.tracking.pose_source import PoseFrame
from planning.errors import InputError

ROLES = {"tool": "T", "patient": "L"}
TOKEN = "0123456789abcdef-token"


class Feed:
    """Frames at 100 Hz of source time, forever (until closed)."""

    def __init__(self) -> None:
        self.k = 0
        self.closed = threading.Event()

    def read(self) -> PoseFrame | None:
        t = self.k / 100.0
        self.k += 1
        return PoseFrame(t, {"T": MarkerPose.missing("T", t)}, self.k, None, {"step": "test"})

    def close(self) -> None:
        self.closed.set()


@pytest.fixture
def server():
    srv = StationServer(StationState(ROLES), Feed(), None, port=0, paced=True, step="x")
    srv.start()
    yield srv
    srv.close()


async def _collect(url: str, n: int, delay: float = 0.0) -> list[dict]:
    out = []
    async with aiohttp.ClientSession() as s, s.ws_connect(url) as ws:
        async for msg in ws:
            out.append(json.loads(msg.data))
            if len(out) >= n:
                break
            if delay:
                await asyncio.sleep(delay)
            if out[-1]["type"] == "frame":
                await ws.send_str(json.dumps({"type": "ack", "seq": out[-1]["seq"]}))
    return out


def test_hello_first_then_frames_to_two_clients(server):
    host, port = server.address
    url = f"ws://{host}:{port}/ws"

    async def both():
        return await asyncio.wait_for(asyncio.gather(_collect(url, 20), _collect(url, 20)), 60)

    for msgs in asyncio.run(both()):
        assert msgs[0]["type"] == "hello" and validate_message(msgs[0]) == "hello"
        frames = msgs[1:]
        assert all(validate_message(m) == "frame" for m in frames)
        seqs = [m["seq"] for m in frames]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
        assert frames[-1]["step"] == "test"
        assert server.recent(seqs[-1]) is not None
    assert server.stats.clients_accepted == 2


def test_a_slow_client_gets_the_newest_frames_not_a_queue(server):
    host, port = server.address
    msgs = asyncio.run(asyncio.wait_for(_collect(f"ws://{host}:{port}/ws", 8, delay=0.25), 60))
    frames = msgs[1:]
    gaps = [b["seq"] - a["seq"] for a, b in itertools.pairwise(frames)]
    # frames were skipped, not queued (the first WINDOW frames may be consecutive)
    assert sum(g > 1 for g in gaps) >= len(gaps) - WINDOW
    newest = server.latest()["seq"]
    assert newest - frames[-1]["seq"] < 500  # the last one read was recent, not from a backlog
    assert server.stats.dropped > 0


def test_drop_clients_closes_the_websockets(server):
    host, port = server.address

    async def run():
        async with aiohttp.ClientSession() as s, s.ws_connect(f"ws://{host}:{port}/ws") as ws:
            await ws.receive()  # hello
            await ws.receive()
            await asyncio.get_running_loop().run_in_executor(None, server.drop_clients)
            while True:
                msg = await asyncio.wait_for(ws.receive(), 30)
                if msg.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED):
                    return True

    assert asyncio.run(run())


def test_token_is_required_when_set():
    srv = StationServer(StationState(ROLES), Feed(), None, port=0, token=TOKEN)
    host, port = srv.start()
    try:

        async def run():
            async with aiohttp.ClientSession() as s:
                base = f"http://{host}:{port}"
                codes = []
                for path in ("/", "/?token=wrong", f"/?token={TOKEN}", "/ws"):
                    async with s.get(base + path) as r:
                        codes.append(r.status)
                async with s.ws_connect(f"ws://{host}:{port}/ws?token={TOKEN}") as ws:
                    hello = json.loads((await ws.receive()).data)
                return codes, hello

        codes, hello = asyncio.run(asyncio.wait_for(run(), 60))
        assert codes == [403, 403, 200, 403]
        assert hello["type"] == "hello"
    finally:
        srv.close()


def test_a_cross_origin_websocket_is_refused(server):
    host, port = server.address

    async def run(origin):
        async with aiohttp.ClientSession() as s:
            try:
                async with s.ws_connect(f"ws://{host}:{port}/ws", headers={"Origin": origin}) as ws:
                    return json.loads((await ws.receive()).data)["type"]
            except aiohttp.WSServerHandshakeError as exc:
                return exc.status

    assert asyncio.run(asyncio.wait_for(run("http://evil.example"), 60)) == 403
    assert asyncio.run(asyncio.wait_for(run(f"http://{host}:{port}"), 60)) == "hello"


def test_static_files_are_served(server):
    host, port = server.address

    async def run():
        async with aiohttp.ClientSession() as s:
            out = {}
            for p in ("/static/station.js", "/static/views.js", "/static/three.module.min.js",
                      "/static/THREE_LICENSE", "/static/", "/static/../server.py"):  # fmt: skip
                async with s.get(f"http://{host}:{port}{p}") as r:
                    out[p] = r.status
            return out

    codes = asyncio.run(asyncio.wait_for(run(), 60))
    assert all(codes[p] == 200 for p in list(codes)[:4])
    assert codes["/static/"] in (403, 404) and codes["/static/../server.py"] in (403, 404)


def test_duration_ends_the_loop_and_closes_the_source():
    feed = Feed()
    srv = StationServer(StationState(ROLES), feed, None, port=0, duration=0.3)
    srv.start()
    try:
        assert srv.wait(30)
        assert feed.closed.is_set()
        assert 1 <= srv.stats.frames <= 60  # at most the source's pace (100 Hz)
    finally:
        srv.close()


def test_bind_and_port_checks():
    with pytest.raises(InputError, match="--host"):
        StationServer(StationState(ROLES), Feed(), None, host="0.0.0.0")
    with pytest.raises(InputError):
        StationServer(StationState(ROLES), Feed(), None, port=70000)


def test_pacing_follows_the_timestamps():
    srv = StationServer(StationState(ROLES), Feed(), None, port=0, duration=1.0)
    t0 = time.monotonic()
    srv.start()
    try:
        assert srv.wait(30)
    finally:
        srv.close()
    assert time.monotonic() - t0 >= 0.9
    assert srv.stats.frames <= 110  # 100 Hz of source time, not as fast as possible
