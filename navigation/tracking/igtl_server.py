"""OpenIGTLink server: stream tracked transforms and status to 3D Slicer, PLUS clients...

Messages are encoded with ``pyigtl`` (header version 1, understood by every Slicer/PLUS
release); the transport is this module's own, because ``pyigtl.OpenIGTLinkServer``
binds only 127.0.0.1 or the address of ``eth0`` (never a chosen one), serves one client at a
time, installs SIGINT/SIGTERM handlers, keeps a shared 100-message queue that a late client
receives stale, and spins on a closed socket.  Here:

- the server binds ``127.0.0.1`` unless another address is given explicitly (``host=``);
- every client gets its own writer thread and a bounded queue of message *batches* (one batch
  per tracked frame); :meth:`IGTLServer.send` only appends to those queues, so a slow, stalled
  or vanished client never blocks the tracking loop — the oldest batches are dropped (counted)
  and a client that accepts no byte for ``stall_timeout`` seconds is disconnected;
- a batch is packed once and never cut: clients always receive whole messages;
- incoming messages (e.g. Slicer's ``GET_``/``STT_`` queries) are read and discarded.

The messages themselves (names, units, status strings) are :mod:`navigation.tracking.igtl_messages`.
"""

from __future__ import annotations

import collections
import contextlib
import errno
import logging
import select
import socket
import threading
import time
from collections.abc import Sequence
from typing import Any, NamedTuple

from navigation.tracking.igtl_messages import require_pyigtl
from planning.errors import InputError, NetworkError

log = logging.getLogger(__name__)

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 18944  #: the IANA port of OpenIGTLink


# --- transport -----------------------------------------------------------------------------


class _Batch:
    """The messages of one frame, packed lazily once for all clients."""

    __slots__ = ("_data", "messages")

    def __init__(self, messages: Sequence[Any]) -> None:
        self.messages = list(messages)
        self._data: bytes | None = None

    @property
    def data(self) -> bytes:
        if self._data is None:
            self._data = b"".join(m.pack() for m in self.messages)
        return self._data


class ServerStats(NamedTuple):
    """Counters: batches queued (``sent``), dropped for slow clients, clients accepted and
    clients disconnected for stalling."""

    sent: int
    dropped: int
    clients_accepted: int
    clients_stalled: int


class _Client:
    def __init__(self, server: IGTLServer, sock: socket.socket, addr: Any) -> None:
        self.server = server
        self.sock = sock
        self.addr = addr
        self.queue: collections.deque[_Batch] = collections.deque(maxlen=server.max_queue)
        self.wake = threading.Event()
        self.alive = True
        self.dropped = 0
        self.bytes_sent = 0
        sock.setblocking(False)
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.thread = threading.Thread(target=self._run, name=f"igtl-client-{addr}", daemon=True)

    def push(self, batch: _Batch) -> None:
        if len(self.queue) == self.queue.maxlen:
            self.dropped += 1
            self.server._dropped += 1
        self.queue.append(batch)
        self.wake.set()

    def _run(self) -> None:
        pending = memoryview(b"")
        last_progress = time.monotonic()
        try:
            while self.alive and not self.server._stopping.is_set():
                if not pending and self.queue:
                    with contextlib.suppress(IndexError):
                        pending = memoryview(self.queue.popleft().data)
                    last_progress = time.monotonic()
                wlist = [self.sock] if pending else []
                readable, writable, _ = select.select([self.sock], wlist, [], 0.05)
                if readable:
                    try:
                        chunk = self.sock.recv(65536)
                    except (BlockingIOError, InterruptedError):
                        chunk = None
                    if chunk == b"":  # orderly close by the client
                        return
                if writable and pending:
                    try:
                        n = self.sock.send(pending)
                    except (BlockingIOError, InterruptedError):
                        n = 0
                    if n:
                        pending = pending[n:]
                        self.bytes_sent += n
                        last_progress = time.monotonic()
                if pending and time.monotonic() - last_progress > self.server.stall_timeout:
                    self.alive = False  # gone from ``clients`` before it shows in the stats
                    with self.server._lock:
                        self.server._stalled += 1
                    log.warning("OpenIGTLink client %s stalled; disconnecting", self.addr)
                    return
                if not pending and not self.queue:
                    self.wake.wait(0.05)
                    self.wake.clear()
        except OSError as exc:  # connection reset, broken pipe...
            log.info("OpenIGTLink client %s gone: %s", self.addr, exc)
        finally:
            self.alive = False
            with contextlib.suppress(OSError):
                self.sock.close()


def _bind(host: str, port: int) -> socket.socket:
    if not isinstance(port, int) or not 0 <= port <= 65535:
        raise InputError(field="port", value=port, expected="an integer 0..65535 (0 = any free)")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (socket.gaierror, UnicodeError) as exc:
        raise NetworkError(
            f"host: cannot resolve {host!r} ({exc}); expected an address of this machine, "
            "e.g. 127.0.0.1"
        ) from None
    family, socktype, proto, _, sockaddr = infos[0]
    sock = socket.socket(family, socktype, proto)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(sockaddr)
        sock.listen(8)
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise NetworkError(
                f"port {port} on {host} is already in use (another OpenIGTLink server?); "
                "choose another with --port"
            ) from None
        if exc.errno == errno.EADDRNOTAVAIL:
            raise NetworkError(
                f"host: cannot listen on {host}:{port}: not an address of this machine"
            ) from None
        if exc.errno == errno.EACCES:
            raise NetworkError(
                f"port {port}: permission denied (ports below 1024 need privileges)"
            ) from None
        raise NetworkError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    sock.settimeout(0.1)
    return sock


class IGTLServer:
    """A non-blocking OpenIGTLink server (TCP) for any number of clients.

    Parameters
    ----------
    host: address to bind; ``127.0.0.1`` by default (``0.0.0.0`` exposes it on every
        interface — only when asked explicitly).
    port: TCP port (``0`` picks a free one; see :attr:`address`).
    max_queue: batches kept per client when it is slower than tracking (oldest dropped).
    stall_timeout: a client that accepts no byte for this long [s] is disconnected.
    """

    def __init__(
        self,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        *,
        max_queue: int = 8,
        stall_timeout: float = 2.0,
    ) -> None:
        require_pyigtl()
        if max_queue < 1:
            raise InputError(field="max_queue", value=max_queue, expected="≥ 1")
        if not stall_timeout > 0:
            raise InputError(field="stall_timeout", value=stall_timeout, expected="> 0 s")
        self.max_queue = int(max_queue)
        self.stall_timeout = float(stall_timeout)
        self._sock = _bind(host, port)
        self.address: tuple[str, int] = self._sock.getsockname()[:2]
        if self.address[0] not in ("127.0.0.1", "::1"):
            log.warning("OpenIGTLink server listening on %s:%d (not loopback)", *self.address)
        self._clients: list[_Client] = []
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._sent = 0
        self._dropped = 0
        self._accepted = 0
        self._stalled = 0
        self._thread = threading.Thread(target=self._accept_loop, name="igtl-accept", daemon=True)
        self._thread.start()

    def _accept_loop(self) -> None:
        while not self._stopping.is_set():
            try:
                conn, addr = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                if self._stopping.is_set():
                    return
                time.sleep(0.05)
                continue
            client = _Client(self, conn, addr)
            with self._lock:
                self._clients = [c for c in self._clients if c.alive] + [client]
                self._accepted += 1
            client.thread.start()
            log.info("OpenIGTLink client connected from %s", addr)

    @property
    def clients(self) -> int:
        """Clients currently connected."""
        with self._lock:
            return sum(c.alive for c in self._clients)

    def is_connected(self) -> bool:
        return self.clients > 0

    @property
    def stats(self) -> ServerStats:
        return ServerStats(self._sent, self._dropped, self._accepted, self._stalled)

    def send(self, messages: Sequence[Any]) -> int:
        """Queue one batch of messages for every connected client; never blocks.

        Returns the number of clients it was queued for (0 when nobody listens: the batch is
        discarded, a late client never receives stale data).
        """
        with self._lock:
            clients = [c for c in self._clients if c.alive]
            self._clients = clients
        if not clients or not messages:
            return 0
        batch = _Batch(messages)
        for c in clients:
            c.push(batch)
        self._sent += 1
        return len(clients)

    def wait_for_client(self, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] for a client; True when one is connected."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.clients:
                return True
            time.sleep(0.01)
        return self.clients > 0

    def close(self) -> None:
        """Stop accepting, disconnect clients and join the threads (idempotent)."""
        if self._stopping.is_set():
            return
        self._stopping.set()
        with contextlib.suppress(OSError):
            self._sock.close()
        self._thread.join(timeout=2.0)
        with self._lock:
            clients = list(self._clients)
        for c in clients:
            c.alive = False
            c.wake.set()
        for c in clients:
            c.thread.join(timeout=2.0)

    def __enter__(self) -> IGTLServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = [
    "DEFAULT_HOST",
    "DEFAULT_PORT",
    "IGTLServer",
    "ServerStats",
]
