"""The station's clients: one WebSocket each, frames flow-controlled by acknowledgement.

A :class:`Client` is what the server (:mod:`navigation.station.server`) keeps of one
connected page.  Frames go through a *single pending slot*: :meth:`Client.offer` puts the
newest frame there, replacing (and reporting as dropped) one not yet sent, and
:meth:`Client.send_frames` sends from it while fewer than :data:`WINDOW` frames are
unacknowledged — the page answers each frame with ``{"type": "ack", "seq": n}``
(:meth:`Client.acknowledge`), so no frame waits in a socket buffer and a slow page gets the
newest frame, never a queue.  Other messages (the procedure's, a command's result) are sent
at once, not flow-controlled (:meth:`Client.send_message`).

The helpers at the end decode a client's text messages (size-limited JSON, acks, commands).
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Callable
from typing import Any

from aiohttp import web

from navigation.station.operator_events import MAX_MESSAGE

#: Frames a client may have unacknowledged.
WINDOW = 2


class Client:
    """One connected page (module docstring)."""

    def __init__(self, ws: web.WebSocketResponse) -> None:
        self.ws = ws
        self.pending: str | None = None
        self.event = asyncio.Event()
        self.in_flight = 0
        self.acked = asyncio.Event()
        self.sending: set[asyncio.Future[None]] = set()  # procedure messages being sent
        self.tasks: set[asyncio.Future[None]] = set()  # commands being applied

    def offer(self, text: str) -> bool:
        """Put a frame in the pending slot; ``True`` when it replaced one (a dropped frame)."""
        dropped = self.pending is not None
        self.pending = text
        self.event.set()
        return dropped

    def acknowledge(self) -> None:
        """The page acknowledged a frame: one more may be sent."""
        self.in_flight = max(0, self.in_flight - 1)
        self.acked.set()

    async def send_frames(self, on_sent: Callable[[], None]) -> None:
        """Send pending frames within the window until the socket closes (``on_sent`` after
        each frame sent)."""
        try:
            while not self.ws.closed:
                await self.event.wait()
                while self.in_flight >= WINDOW and not self.ws.closed:
                    self.acked.clear()
                    await self.acked.wait()
                self.event.clear()
                text, self.pending = self.pending, None
                if text is not None and not self.ws.closed:
                    self.in_flight += 1
                    await self.ws.send_str(text)
                    on_sent()
        except (ConnectionError, RuntimeError):
            pass  # the client went away; its handler cleans up

    def send_message(self, text: str) -> None:
        """Send a message now, outside the frames' flow control (from the event loop)."""
        if not self.ws.closed:
            task = asyncio.ensure_future(_send(self.ws, text))
            self.sending.add(task)
            task.add_done_callback(self.sending.discard)


async def _send(ws: web.WebSocketResponse, text: str) -> None:
    try:
        await ws.send_str(text)
    except (ConnectionError, RuntimeError):
        pass  # the client went away; its handler cleans up


def decode(data: str, limit: int = MAX_MESSAGE) -> Any:
    """A client's text message decoded (``None`` if longer than ``limit`` or not JSON)."""
    try:
        return json.loads(data) if len(data) <= limit else None
    except ValueError:
        return None


def is_ack(data: str) -> bool:
    """Whether a client's text message is a frame acknowledgement."""
    msg = decode(data, 200)
    return isinstance(msg, dict) and msg.get("type") == "ack"


def command_message(data: str) -> dict[str, Any] | None:
    """A client's ``command`` message as a dict, or ``None``."""
    msg = decode(data, 500)
    return msg if isinstance(msg, dict) and msg.get("type") == "command" else None


__all__ = ["WINDOW", "Client", "command_message", "decode", "is_ack"]
