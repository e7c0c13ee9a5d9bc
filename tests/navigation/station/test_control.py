"""The station's robot controls without a browser or a robot: a fake RobotControl behind the
server; commands over the WebSocket are applied and answered with the state after them;
frames carry the robot's status; bad commands and freehand mode are refused."""

from __future__ import annotations

import asyncio
import json
import threading

import aiohttp
import pytest

from navigation.markers.pose import MarkerPose
from navigation.station.control import (
    COMMANDS,
    CommandResult,
    RobotControl,
    RobotStatus,
    check_command,
)
from navigation.station.schema import validate_message
from navigation.station.server import StationServer
from navigation.station.state import StationState
from navigation.tracking.pose_source import PoseFrame
from planning.errors import InputError

ROLES = {"tool": "T", "patient": "L"}


class Feed:
    def __init__(self) -> None:
        self.k = 0

    def read(self) -> PoseFrame:
        self.k += 1
        t = self.k / 100.0
        return PoseFrame(t, {"T": MarkerPose.missing("T", t)}, self.k)

    def close(self) -> None:
        pass


class FakeRobot(RobotControl):
    """A two-state machine: ``drill`` until e-stopped (``fault``), ``ack`` resets to idle."""

    def __init__(self) -> None:
        self.state, self.cause = "drill", None
        self.calls: list[str] = []
        self.threads: set[str] = set()

    def status(self) -> RobotStatus:
        return RobotStatus(self.state, self.cause, False, 1.0)

    def command(self, name: str) -> CommandResult:
        self.calls.append(name)
        self.threads.add(threading.current_thread().name)
        if name == "estop":
            self.state, self.cause = "fault", "operator e-stop"
            return CommandResult(name, True, "stopped", self.status())
        if name == "ack" and self.state == "fault":
            self.state, self.cause = "idle", None
            return CommandResult(name, True, "reset", self.status())
        return CommandResult(name, False, "nothing to do", self.status())


async def _session(url: str, commands: list[dict]) -> tuple[list[dict], list[dict]]:
    """Send ``commands`` after the first frame; returns (frames, command results)."""
    frames: list[dict] = []
    results: list[dict] = []
    async with aiohttp.ClientSession() as s, s.ws_connect(url) as ws:
        sent = False
        async for msg in ws:
            m = json.loads(msg.data)
            if m["type"] == "frame":
                frames.append(m)
                await ws.send_str(json.dumps({"type": "ack", "seq": m["seq"]}))
                if not sent:
                    for c in commands:
                        await ws.send_str(json.dumps(c))
                    sent = True
            elif m["type"] == "command_result":
                results.append(m)
            if len(results) == len(commands) and len(frames) > 5:
                break
    return frames, results


def _run(srv: StationServer, commands: list[dict]):
    host, port = srv.address
    return asyncio.run(asyncio.wait_for(_session(f"ws://{host}:{port}/ws", commands), 60))


def test_commands_reach_the_robot_and_come_back_with_its_state():
    robot = FakeRobot()
    srv = StationServer(StationState(ROLES), Feed(), None, port=0, mode="robot", control=robot)
    srv.start()
    try:
        cmds = [
            {"type": "command", "id": 1, "command": "estop"},
            {"type": "command", "id": 2, "command": "hold"},
            {"type": "command", "id": 3, "command": "ack"},
            {"type": "command", "id": 4, "command": "launch"},
        ]
        frames, results = _run(srv, cmds)
    finally:
        srv.close()
    by_id = {r["id"]: r for r in results}
    assert by_id[1]["ok"] and by_id[1]["robot"]["state"] == "fault"
    assert by_id[1]["robot"]["cause"] == "operator e-stop"
    assert not by_id[2]["ok"] and by_id[2]["message"] == "nothing to do"
    assert by_id[3]["ok"] and by_id[3]["robot"]["state"] == "idle"
    assert not by_id[4]["ok"] and "launch" in by_id[4]["message"]  # never reached the robot
    assert robot.calls == ["estop", "hold", "ack"]
    assert "station-http" not in robot.threads  # applied off the event loop
    assert all(validate_message(f) == "frame" for f in frames)
    assert frames[0]["robot"]["state"] in {"drill", "fault", "idle"}
    assert frames[-1]["robot"]["commands"] == list(COMMANDS)
    assert len(srv.commands) == 4


def test_freehand_mode_refuses_commands():
    srv = StationServer(StationState(ROLES), Feed(), None, port=0)
    srv.start()
    try:
        frames, results = _run(srv, [{"type": "command", "id": 7, "command": "estop"}])
    finally:
        srv.close()
    assert results[0]["id"] == 7 and not results[0]["ok"]
    assert "robot mode" in results[0]["message"] and results[0]["robot"] is None
    assert frames[-1]["robot"] is None


def test_a_mode_and_a_control_go_together():
    with pytest.raises(InputError, match="--mode"):
        StationServer(StationState(ROLES), Feed(), None, port=0, mode="robot")
    with pytest.raises(InputError, match="--mode"):
        StationServer(StationState(ROLES), Feed(), None, port=0, control=FakeRobot())
    with pytest.raises(InputError, match="RobotControl"):
        StationServer(StationState(ROLES), Feed(), None, port=0, mode="robot", control=object())


@pytest.mark.parametrize("bad", ["launch", "", None, 3])
def test_check_command(bad):
    with pytest.raises(InputError, match="command"):
        check_command(bad)
    assert check_command("estop") == "estop"


def test_abort_is_a_command_of_the_page():
    """``abort`` (the supervisor's retract along the drill's axis) is offered with the others
    and reaches the robot; the page has its button."""
    from pathlib import Path

    import navigation.station as station

    assert COMMANDS == ("hold", "estop", "abort", "ack", "start")
    assert check_command("abort") == "abort"
    assert RobotStatus("hold", None, False, 0.0).to_dict()["commands"] == list(COMMANDS)
    static = Path(station.__file__).parent / "static"
    assert '<button id="btn-abort"' in (static / "index.html").read_text()
    assert '["btn-abort", "abort"]' in (static / "station.js").read_text()
    robot = FakeRobot()
    srv = StationServer(StationState(ROLES), Feed(), None, port=0, mode="robot", control=robot)
    srv.start()
    try:
        _, results = _run(srv, [{"type": "command", "id": 9, "command": "abort"}])
    finally:
        srv.close()
    assert robot.calls == ["abort"] and results[0]["command"] == "abort"
