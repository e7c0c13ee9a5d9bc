"""The navigation station's server: the tracking loop and an aiohttp WebSocket broadcaster.

:class:`StationServer` runs two threads:

* the **tracking loop** reads :class:`~navigation.tracking.pose_source.PoseFrame` objects
  from a source (the tracker on camera images, a replay...; anything with ``read()`` and
  ``close()``), paces them by their timestamps when asked, turns each into a ``frame``
  message through :class:`~navigation.station.state.StationState` and hands the JSON text
  to the event loop;
* the **event loop** (aiohttp) serves the page (``/``, ``/static/...``) and the WebSocket
  (``/ws``).  Each client gets the ``hello`` message (the heavy static scene) once on
  connect, then frames.  Flow control is by acknowledgement: the client answers each frame
  with ``{"type": "ack", "seq": n}`` and the server keeps at most :data:`WINDOW` frames
  unacknowledged per client, so no frame waits in a socket buffer.  Every client has a
  single pending slot: a frame that arrives while the client may not receive *replaces* the
  pending one (counted as dropped), so a slow client gets the newest frame and the server
  never queues without bound.

In robot mode the server is given a :class:`~navigation.station.control.RobotControl`: every
frame carries its status (``robot``), and a client's ``{"type": "command", "id", "command"}``
is applied off the event loop (a worker thread) and answered to that client with a
``command_result`` holding the supervisor's state after it (:mod:`navigation.station.control`).

The per-client flow control (window, pending slot) is :mod:`navigation.station.clients`.
Frames stamped with their camera exposure are handed to the clients at exposure +
``send_delay`` (:mod:`navigation.station.pacing`, a de-jitter buffer: the camera's cadence
kept, so that no two frames reach a page within one display refresh).

Security (:mod:`navigation.station.access`): :func:`check_bind` refuses a non-loopback address
without a token; with a token, ``/`` and ``/ws`` require ``?token=...`` (compared in constant
time); a WebSocket opened by a page of another origin is refused (a browser always sends
``Origin``).  The access log is off (a token in a URL must not land in a log) and nothing about
the patient is logged.
"""

from __future__ import annotations

import asyncio
import collections
import json
import logging
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from aiohttp import WSMsgType, web

from navigation.station.access import MIN_TOKEN, check_bind, is_loopback, same_origin, token_ok
from navigation.station.clients import WINDOW, Client, command_message, decode, is_ack
from navigation.station.control import RobotControl, check_command
from navigation.station.operator_events import is_event_message
from navigation.station.pacing import MAX_SEND_DELAY, SEND_DELAY, SendPacer
from navigation.station.schema import frame_message, hello_message
from navigation.station.state import StationState
from navigation.tracking.pose_source import PoseFrame
from planning.errors import DentnavError, InputError

log = logging.getLogger("dentnav.station")
STATIC = Path(__file__).resolve().parent / "static"
#: Frames kept for :meth:`StationServer.recent` (tests, diagnostics).
RECENT = 2048


class FrameFeed(Protocol):
    """What the tracking loop reads: ``read()`` → a pose frame or ``None`` at the end."""

    def read(self) -> PoseFrame | None: ...

    def close(self) -> None: ...


@dataclass
class ServerStats:
    """Counters: frames tracked, clients accepted, frames sent / dropped (all clients)."""

    frames: int = 0
    clients_accepted: int = 0
    sent: int = 0
    dropped: int = 0


class StationServer:
    """The station (module docstring).

    Args:
        state: the per-frame logic (roles, guide, banner).
        source: the frame feed; closed when the loop ends.
        scene: the static scene (:meth:`StationScene.message_body`) or ``None``.
        host, port: where to listen (port 0: any free port, see :attr:`address`).
        token: required on ``/`` and ``/ws`` when given.
        paced: sleep so frames are emitted at their timestamps' pace (sim, replay).
        duration: stop the loop after this many seconds of wall-clock time.
        step: the procedure step shown when a frame's ``extra`` has none.
        source_name: shown on the page (``sim``, ``replay``...).
        procedure: the procedure walked from the page
            (:class:`~navigation.station.procedure.StationProcedure`): every frame goes to
            it, a client's operator events too, and its messages go to every client.
        mode: ``freehand`` or ``robot``.
        control: the robot's controls in robot mode (:mod:`navigation.station.control`).
        send_delay: frames with an exposure stamp are sent at exposure + this [s]
            (:data:`~navigation.station.pacing.SEND_DELAY`); ``None``: when ready.
    """

    def __init__(
        self,
        state: StationState,
        source: FrameFeed,
        scene: Mapping[str, Any] | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 8765,
        token: str | None = None,
        paced: bool = True,
        duration: float | None = None,
        step: str | None = None,
        source_name: str = "",
        mode: str = "freehand",
        procedure: Any | None = None,
        control: RobotControl | None = None,
        send_delay: float | None = SEND_DELAY,
    ) -> None:
        check_bind(host, token)
        self.pacer = SendPacer(send_delay)
        if not (isinstance(port, int) and 0 <= port <= 65535):
            raise InputError(field="--port", value=port, expected="an integer 0–65535")
        self.state, self.source = state, source
        self.host, self.port, self.token = host, port, token
        self.paced, self.duration, self.step = paced, duration, step
        self.procedure = procedure
        if control is not None and not isinstance(control, RobotControl):
            raise InputError(
                field="control", value=type(control).__name__, expected="a RobotControl"
            )
        if (mode == "robot") != (control is not None):
            raise InputError(field="--mode", value=mode, expected="robot with a control only")
        self.control = control
        #: every command applied: ``command_result`` messages, oldest first (tests, audit)
        self.commands: list[dict[str, Any]] = []
        self._hello = json.dumps(
            hello_message(
                scene,
                state.roles,
                state.banner_config,
                mode=mode,
                source=source_name,
                max_age=state.max_age,
            )
        )
        self.stats = ServerStats()
        self.error: BaseException | None = None
        self.address: tuple[str, int] = (host, port)
        self._recent: collections.deque[dict[str, Any]] = collections.deque(maxlen=RECENT)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._done = threading.Event()
        self._clients: set[Client] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._runner: web.AppRunner | None = None
        self._threads: list[threading.Thread] = []

    # --- lifecycle ------------------------------------------------------------------------

    def start(self, timeout: float = 30.0) -> tuple[str, int]:
        """Bind and start both threads; returns the bound ``(host, port)``."""
        ready = threading.Event()
        srv = threading.Thread(target=self._serve, args=(ready,), name="station-http", daemon=True)
        srv.start()
        if not ready.wait(timeout) or self.error is not None:
            err = self.error
            self.close()
            self.source.close()
            if isinstance(err, OSError | DentnavError):
                raise err
            raise InputError(field="server", value=repr(err), expected="a server that starts")
        trk = threading.Thread(target=self._track, name="station-tracking", daemon=True)
        trk.start()
        self._threads = [srv, trk]
        return self.address

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the tracking loop has ended (source exhausted, duration, stop)."""
        return self._done.wait(timeout)

    def close(self) -> None:
        """Stop the loop and the server, close the source (idempotent)."""
        self._stop.set()
        loop = self._loop
        if loop is not None and loop.is_running():
            loop.call_soon_threadsafe(loop.stop)
        for th in self._threads:
            if th is not threading.current_thread():
                th.join(timeout=10.0)
        self._threads = []

    @property
    def clients(self) -> int:
        """Clients connected now."""
        return len(self._clients)

    def recent(self, seq: int) -> dict[str, Any] | None:
        """The ``frame`` message with sequence number ``seq`` if still kept."""
        with self._lock:
            for m in reversed(self._recent):
                if m["seq"] == seq:
                    return m
        return None

    def latest(self) -> dict[str, Any] | None:
        """The newest ``frame`` message."""
        with self._lock:
            return self._recent[-1] if self._recent else None

    def drop_clients(self, timeout: float = 10.0) -> None:
        """Close every client's WebSocket from the server side (they may reconnect)."""
        if self._loop is None:
            return
        fut = asyncio.run_coroutine_threadsafe(self._close_all(), self._loop)
        fut.result(timeout)

    # --- tracking thread --------------------------------------------------------------------

    def _track(self) -> None:
        t_start = time.monotonic()
        t0 = None
        try:
            while not self._stop.is_set():
                if self.duration is not None and time.monotonic() - t_start >= self.duration:
                    break
                pf = self.source.read()
                if pf is None:
                    break
                t0 = pf.timestamp if t0 is None else t0
                if self.paced:
                    delay = (pf.timestamp - t0) - (time.monotonic() - t_start)
                    if delay > 0 and self._stop.wait(delay):
                        break
                extra = pf.extra if isinstance(pf.extra, Mapping) else {}
                robot = None if self.control is None else self.control.status().to_dict()
                fs = self.state.process(pf, step=extra.get("step", self.step), robot=robot)
                msg = frame_message(fs, time.time() * 1000.0)
                exposure = extra.get("exposure_unix_ms")
                if exposure is not None:  # the camera's stamp (latency, pacing)
                    msg["exposure_unix_ms"] = round(float(exposure), 2)
                text = json.dumps(msg)
                with self._lock:
                    self._recent.append(msg)
                self.stats.frames += 1
                due = self.pacer.due(exposure, time.time())
                loop = self._loop
                if loop is not None and loop.is_running():
                    loop.call_soon_threadsafe(self._publish_at, text, due)
                if self.procedure is not None:
                    self._post([json.dumps(m) for m in self.procedure.track(pf)])
        except Exception as exc:  # reported by the CLI; the server keeps serving the last frame
            self.error = exc
            log.error("tracking loop stopped: %s", exc)
        finally:
            try:
                self.source.close()
            finally:
                self._done.set()

    # --- event-loop thread ------------------------------------------------------------------

    def _serve(self, ready: threading.Event) -> None:
        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        try:
            loop.run_until_complete(self._start_site())
        except BaseException as exc:
            self.error = exc
            ready.set()
            loop.close()
            return
        self._loop = loop
        ready.set()
        try:
            loop.run_forever()
        finally:
            loop.run_until_complete(self._shutdown())
            loop.close()

    async def _start_site(self) -> None:
        app = web.Application()
        app.router.add_get("/", self._index)
        app.router.add_get("/ws", self._ws)
        app.router.add_static("/static/", STATIC, show_index=False)
        self._runner = web.AppRunner(app, access_log=None, handle_signals=False)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        await site.start()
        sockets = getattr(site._server, "sockets", None) or []
        if sockets:
            self.address = tuple(sockets[0].getsockname()[:2])  # type: ignore[assignment]

    async def _shutdown(self) -> None:
        await self._close_all()
        if self._runner is not None:
            await self._runner.cleanup()

    async def _close_all(self) -> None:
        for c in list(self._clients):
            await c.ws.close()

    def _authorised(self, request: web.Request) -> bool:
        return token_ok(self.token, request.query.get("token", ""))

    async def _index(self, request: web.Request) -> web.StreamResponse:
        if not self._authorised(request):
            raise web.HTTPForbidden(text="token required")
        return web.FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    async def _ws(self, request: web.Request) -> web.StreamResponse:
        if not self._authorised(request):
            raise web.HTTPForbidden(text="token required")
        if not same_origin(request.headers.get("Origin"), request.host):
            raise web.HTTPForbidden(text="cross-origin WebSocket refused")
        ws = web.WebSocketResponse(heartbeat=10.0)
        await ws.prepare(request)
        client = Client(ws)
        self.stats.clients_accepted += 1
        await ws.send_str(self._hello)
        if self.procedure is not None:
            await ws.send_str(json.dumps(self.procedure.message()))
        self._clients.add(client)
        log.info("client connected (%d now)", len(self._clients))
        sender = asyncio.ensure_future(client.send_frames(self._sent))
        try:
            async for msg in ws:
                if msg.type == WSMsgType.ERROR:
                    break
                if msg.type != WSMsgType.TEXT:
                    continue
                if is_ack(msg.data):
                    client.acknowledge()
                elif self.procedure is not None and is_event_message(decode(msg.data)):
                    await self._on_event(client, msg.data)
                elif (cmd := command_message(msg.data)) is not None:
                    task = asyncio.ensure_future(self._on_command(client, cmd))
                    client.tasks.add(task)
                    task.add_done_callback(client.tasks.discard)
        finally:
            self._clients.discard(client)
            sender.cancel()
            log.info("client left (%d now)", len(self._clients))
        return ws

    async def _on_command(self, client: Client, cmd: dict[str, Any]) -> None:
        """Apply a page's command in a worker thread and answer that client."""
        reply: dict[str, Any] = {"type": "command_result", "id": cmd.get("id")}
        try:
            name = check_command(cmd.get("command"))
            if self.control is None:
                raise InputError(field="command", value=name, expected="robot mode")
            loop = asyncio.get_running_loop()
            res = await loop.run_in_executor(None, self.control.command, name)
            reply.update(command=name, ok=res.ok, message=res.message, robot=res.status.to_dict())
        except DentnavError as exc:
            status = None if self.control is None else self.control.status().to_dict()
            reply.update(command=cmd.get("command"), ok=False, message=str(exc), robot=status)
        self.commands.append(reply)
        log.info("command %s: %s", reply["command"], "ok" if reply["ok"] else "refused")
        if not client.ws.closed:
            await client.ws.send_str(json.dumps(reply))

    async def _on_event(self, client: Client, data: str) -> None:
        """A page's operator event: applied off the event loop; the error to its sender,
        the procedure's message to every client."""
        loop = asyncio.get_running_loop()
        out, reply = await loop.run_in_executor(None, self.procedure.on_text, data)
        if reply is not None and not client.ws.closed:
            await client.ws.send_str(json.dumps(reply))
        if out is not None:
            self._broadcast(json.dumps(out))

    def _post(self, texts: list[str]) -> None:
        """From the tracking thread: messages for every client (not flow-controlled)."""
        loop = self._loop
        if texts and loop is not None and loop.is_running():
            for text in texts:
                loop.call_soon_threadsafe(self._broadcast, text)

    def _broadcast(self, text: str) -> None:
        for c in self._clients:
            c.send_message(text)

    def _publish_at(self, text: str, due: float) -> None:
        """Publish at wall-clock time ``due`` [s]; the loop's timers keep the frames' order."""
        loop = asyncio.get_running_loop()
        # the wall clock to the loop's monotonic one, bounded: a step of the wall clock (NTP)
        # never holds a frame longer than the pacing itself can
        wait = min(max(0.0, due - time.time()), MAX_SEND_DELAY + self.pacer.min_gap)
        loop.call_at(loop.time() + wait, self._publish, text)

    def _publish(self, text: str) -> None:
        for c in self._clients:
            if c.offer(text):
                self.stats.dropped += 1

    def _sent(self) -> None:
        self.stats.sent += 1


__all__ = [
    "MIN_TOKEN",
    "WINDOW",
    "FrameFeed",
    "ServerStats",
    "StationServer",
    "check_bind",
    "is_loopback",
]
