"""A client's pending slot, window and message decoding (navigation.station.clients)."""

from __future__ import annotations

import asyncio
import json

from navigation.station.clients import WINDOW, Client, command_message, decode, is_ack


class _Socket:
    """A WebSocket stand-in: records what is sent."""

    def __init__(self) -> None:
        self.closed = False
        self.sent: list[str] = []

    async def send_str(self, text: str) -> None:
        self.sent.append(text)


def test_the_newest_frame_replaces_the_pending_one():
    async def run():
        c = Client(_Socket())
        assert not c.offer("a") and c.offer("b")  # "a" dropped
        assert c.pending == "b"

    asyncio.run(run())


def test_frames_wait_for_acknowledgements_beyond_the_window():
    async def run():
        ws = _Socket()
        c = Client(ws)
        sent = []
        task = asyncio.ensure_future(c.send_frames(lambda: sent.append(1)))
        for k in range(WINDOW + 2):
            c.offer(str(k))
            await asyncio.sleep(0.01)
        assert ws.sent == [str(k) for k in range(WINDOW)] and len(sent) == WINDOW
        c.acknowledge()
        await asyncio.sleep(0.01)
        assert ws.sent[-1] == str(WINDOW + 1)  # the newest, the one before it dropped
        ws.closed = True
        c.acknowledge()
        c.event.set()
        await asyncio.wait_for(task, 5)

    asyncio.run(run())


def test_messages_are_decoded_within_their_limits():
    assert decode('{"a": 1}') == {"a": 1} and decode("not json") is None
    assert is_ack(json.dumps({"type": "ack", "seq": 3})) and not is_ack('{"type": "x"}')
    assert not is_ack(json.dumps({"type": "ack", "pad": "x" * 300}))
    cmd = {"type": "command", "id": 1, "command": "pause"}
    assert command_message(json.dumps(cmd)) == cmd and command_message('{"type": "ack"}') is None
