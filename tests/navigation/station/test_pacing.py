"""The station's send pacing (navigation.station.pacing): a stamped frame is sent at its
exposure + the delay, never before; late and unstamped frames at once; and over a live server
with a jittery feed, the frames reach a client at the camera's cadence."""

from __future__ import annotations

import asyncio
import json
import threading
import time

import aiohttp
import numpy as np
import pytest

from navigation.markers.pose import MarkerPose
from navigation.station.pacing import MAX_SEND_DELAY, SEND_DELAY, SendPacer
from navigation.station.server import StationServer
from navigation.station.state import StationState
from navigation.tracking.pose_source import PoseFrame
from planning.errors import InputError

ROLES = {"tool": "T", "patient": "L"}


def test_a_stamped_frame_waits_for_its_slot():
    p = SendPacer(0.008)
    assert p.due(1000.0, now=1.002) == pytest.approx(1.008)
    assert (p.stats.paced, p.stats.late) == (1, 0)


def test_a_late_frame_goes_at_once_and_is_counted():
    p = SendPacer(0.008)
    assert p.due(1000.0, now=1.0095) == 1.0095
    assert (p.stats.paced, p.stats.late) == (0, 1)


def test_a_frame_is_held_one_refresh_after_the_one_before():
    p = SendPacer(0.008, min_gap=0.0175)
    assert p.due(1000.0, now=1.015) == 1.015  # late by 7 ms: sent when ready
    e = 1000.0 + 1000.0 / 48.0  # the next exposure, ready 1 ms after it: on time...
    assert p.due(e, now=e * 1e-3 + 0.001) == pytest.approx(1.015 + 0.0175)  # ...but held
    assert (p.stats.paced, p.stats.late, p.stats.spaced) == (1, 1, 1)
    e2 = e + 1000.0 / 48.0  # its slot 1.0497 s is still within the gap: 1.05 s
    assert p.due(e2, now=e2 * 1e-3) == pytest.approx(1.015 + 2 * 0.0175)
    e3 = e2 + 1000.0 / 48.0  # back on the camera's cadence: its slot
    assert p.due(e3, now=e3 * 1e-3) == pytest.approx(e3 * 1e-3 + 0.008)
    assert p.stats.spaced == 2


def test_a_camera_faster_than_the_gap_is_not_held():
    p = SendPacer(0.008, min_gap=0.0175)
    for k in range(5):  # 100 Hz, each ready 12 ms after its exposure (late)
        e = 1000.0 + 10.0 * k
        assert p.due(e, now=e * 1e-3 + 0.012) == pytest.approx(e * 1e-3 + 0.012)
    assert (p.stats.late, p.stats.spaced) == (5, 0)


def test_unstamped_frames_and_no_pacing_go_when_ready():
    p = SendPacer(0.008)
    assert p.due(None, now=5.0) == 5.0
    assert p.stats.unstamped == 1
    off = SendPacer(None)
    assert off.due(1000.0, now=1.001) == 1.001
    assert (off.stats.paced, off.stats.late) == (0, 0)


def test_a_bad_gap_is_refused():
    with pytest.raises(InputError, match=r"min_gap.*0–0\.1 s"):
        SendPacer(0.008, min_gap=-1.0)


def test_the_default_is_within_the_accepted_range():
    assert 0 < SEND_DELAY <= MAX_SEND_DELAY
    assert SendPacer().delay == SEND_DELAY


@pytest.mark.parametrize("bad", [-0.001, 0.5, float("nan"), float("inf"), "8"])
def test_a_bad_delay_is_refused(bad):
    with pytest.raises(InputError, match=r"send_delay.*None or 0–0\.1 s"):
        SendPacer(bad)
    with pytest.raises(InputError, match="send_delay"):
        StationServer(StationState(ROLES), JitteryCamera(), None, port=0, send_delay=bad)


class JitteryCamera:
    """Frames exposed at 50 Hz on the wall clock, each ready after 0–6 ms of 'tracking'
    (seeded), stamped like ``dentnav bench navigate``'s camera."""

    def __init__(self, period: float = 0.02) -> None:
        self.period, self.k, self.t0 = period, 0, None
        self.rng = np.random.default_rng(3)
        self.closed = threading.Event()

    def read(self) -> PoseFrame | None:
        now = time.time()
        self.t0 = now if self.t0 is None else self.t0
        self.k = max(self.k + 1, int(np.ceil((now - self.t0) / self.period)))
        exposure = self.t0 + self.k * self.period
        time.sleep(max(0.0, exposure - time.time()) + self.rng.uniform(0.0, 0.006))
        t = self.k * self.period
        return PoseFrame(t, {"T": MarkerPose.missing("T", t)}, self.k, None,
                         {"step": "x", "exposure_unix_ms": exposure * 1e3})  # fmt: skip

    def close(self) -> None:
        self.closed.set()


async def _arrivals(url: str, n: int) -> list[tuple[float, float]]:
    """(exposure, arrival) [s] of the first ``n`` frames a client receives."""
    out = []
    async with aiohttp.ClientSession() as s, s.ws_connect(url) as ws:
        async for msg in ws:
            m = json.loads(msg.data)
            if m["type"] != "frame":
                continue
            out.append((m["exposure_unix_ms"] * 1e-3, time.time()))
            await ws.send_str(json.dumps({"type": "ack", "seq": m["seq"]}))
            if len(out) >= n:
                break
    return out


def _lags(delay: float | None) -> np.ndarray:
    srv = StationServer(StationState(ROLES), JitteryCamera(), None, port=0, paced=False,
                        send_delay=delay)  # fmt: skip
    host, port = srv.start()
    try:
        got = asyncio.run(_arrivals(f"ws://{host}:{port}/ws", 60))
    finally:
        srv.close()
    return np.array([a - e for e, a in got[10:]])  # (the first frames: connection set-up)


def test_paced_frames_arrive_at_their_slot_never_before():
    lag = _lags(0.010)
    assert lag.min() >= 0.010 - 5e-4, lag.min()  # never before exposure + delay
    # ready after 0–6 ms, sent at 10 ms: held at its slot, not queued behind it (the bound
    # leaves a loaded 2-core machine's loopback transport and scheduling 10 ms)
    assert np.percentile(lag, 50) < 0.010 + 0.010, np.percentile(lag, 50)
    unpaced = _lags(None)
    assert unpaced.min() < 0.006, unpaced.min()  # sent when ready: earlier than any slot
