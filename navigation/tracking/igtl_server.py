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

Naming and status convention (see :func:`tracking_messages`)
------------------------------------------------------------

TRANSFORM messages, translation in mm, named ``<From>To<To>`` as Slicer/PLUS expect
(``ToolToReference`` maps tool coordinates to the patient-reference marker frame):

- ``ToolToCamera`` = ``T_cam_tool`` (handpiece marker);
- ``PatientToCamera`` = ``T_cam_patient`` (patient-reference marker);
- ``DigitizerToCamera`` = ``T_cam_digitizer``;
- ``ToolToReference`` = ``inv(T_cam_patient) · T_cam_tool``;
- ``DigitizerToReference`` = ``inv(T_cam_patient) · T_cam_digitizer``;
- ``TipToTool`` = ``T_tool_tip`` (tip calibration), when known;
- ``TipToReference`` = ``ToolToReference · TipToTool``, when the tip calibration is known;
- ``ReferenceToCT`` = ``T_ct_patient`` (registration), when known;
- ``TipToPath`` = ``T_path_tip`` (paper eq. 1), when the chain is available;
- ``TipUncertaintyToPath``, with the tip's predicted covariance ``Σ`` in ``path``
  (``tip_covariance``, e.g. :class:`navigation.guidance.uncertainty.TipUncertainty` ``.cov``
  or the robot's served tip): the 95 % ellipsoid as an affine transform — its linear part
  ``V · diag(√(χ²₃,₉₅ · λ))`` (``Σ = V diag(λ) Vᵀ``, λ in mm²) maps the unit sphere onto the
  ellipsoid in mm, its translation is the tip in ``path`` (zero without ``T_path_tip``): a
  unit sphere model under it in Slicer draws the bound;
- ``<Name>ToCamera`` for any other tracked marker, by its marker name.

A transform is sent only for a frame in which it is valid (every marker it involves has a pose:
status ok, partial or monocular) — never a stale pose.  Status travels in STRING messages
(pyigtl has no STATUS message, and Slicer shows STRING messages as text nodes): for every role,
``ToolStatus`` / ``PatientStatus`` / ``DigitizerStatus`` (and ``<Name>Status``) carry the
:class:`navigation.markers.pose.MarkerStatus` value — ``ok``, ``partial``, ``monocular``,
``missing`` or ``ambiguous`` — in every frame; with guidance, ``GuidanceStatus`` carries its
status and ``Guidance`` a JSON object of the figures (mm, degrees).  With a tip covariance,
``TipCovariance`` carries it in full as JSON — ``{"frame": "Path", "unit": "mm2",
"covariance": [[...] × 3], "lateral_95_mm", "depth_95_mm", "rms_mm"}`` (the message header
of OpenIGTLink 1, which this server keeps for every Slicer/PLUS release, has no metadata, and
pyigtl has no NDARRAY message).  Message timestamps are host time (seconds since 1970) of the
acquisition.
"""

from __future__ import annotations

import collections
import contextlib
import errno
import json
import logging
import select
import socket
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from navigation.markers.pose import MarkerPose, MarkerStatus
from planning.errors import DeviceError, InputError, NetworkError
from planning.se3 import invert

try:  # pyigtl is the optional extra ``dentnav[igtl]``
    import pyigtl
except ImportError:  # pragma: no cover - exercised only without the extra
    pyigtl = None

log = logging.getLogger(__name__)

#: χ² quantiles at 95 % for 1, 2 and 3 degrees of freedom (as navigation.guidance.uncertainty).
_CHI2_95 = {1: 3.841458820694124, 2: 5.991464547107979, 3: 7.814727903251178}

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 18944  #: the IANA port of OpenIGTLink
#: Marker role → the frame name used in transform names.
ROLE_FRAMES = {"tool": "Tool", "patient": "Patient", "digitizer": "Digitizer"}


def _require_pyigtl() -> Any:
    if pyigtl is None:
        raise DeviceError("pyigtl is not installed; install the extra: pip install 'dentnav[igtl]'")
    return pyigtl


# --- messages ------------------------------------------------------------------------------


def transform_message(name: str, T: np.ndarray, timestamp: float) -> Any:
    """A TRANSFORM message named ``name`` for ``T`` [m] (sent in mm, float32)."""
    igtl = _require_pyigtl()
    M = np.array(T, dtype=np.float64)
    M[:3, 3] *= 1000.0
    return igtl.TransformMessage(M, timestamp=timestamp, device_name=name)


def string_message(name: str, text: str, timestamp: float) -> Any:
    """A STRING message named ``name``."""
    igtl = _require_pyigtl()
    return igtl.StringMessage(text, timestamp=timestamp, device_name=name)


def uncertainty_messages(
    cov_path: np.ndarray, timestamp: float, T_path_tip: np.ndarray | None = None
) -> list[Any]:
    """``TipCovariance`` (STRING, JSON in mm²) and ``TipUncertaintyToPath`` (TRANSFORM: the
    95 % ellipsoid) for the tip's covariance ``cov_path`` (3×3, ``path``) [m²] (module
    docstring).

    Raises:
        InputError: not a finite symmetric positive semi-definite 3×3 matrix.
    """
    C = np.asarray(cov_path, dtype=float)
    if C.shape != (3, 3) or not np.all(np.isfinite(C)) or not np.allclose(C, C.T, atol=1e-15):
        raise InputError(
            field="tip_covariance", value=np.shape(C), expected="a finite symmetric 3×3 [m²]"
        )
    lam, V = np.linalg.eigh(0.5 * (C + C.T))
    if lam[0] < -1e-15:
        raise InputError(
            field="tip_covariance", value=f"eigenvalue {lam[0]:.3g} m²",
            expected="positive semi-definite",
        )  # fmt: skip
    lam = np.clip(lam, 0.0, None)
    C_mm = C * 1e6
    text = {
        "frame": "Path",
        "unit": "mm2",
        "covariance": [[float(v) for v in row] for row in C_mm],
        "lateral_95_mm": float(np.sqrt(_CHI2_95[2] * max(np.linalg.eigvalsh(C_mm[:2, :2])[-1], 0))),
        "depth_95_mm": float(np.sqrt(_CHI2_95[1] * max(C_mm[2, 2], 0.0))),
        "rms_mm": float(np.sqrt(max(np.trace(C_mm), 0.0))),
    }
    E = np.eye(4)
    E[:3, :3] = V @ np.diag(np.sqrt(_CHI2_95[3] * lam * 1e6))  # the unit sphere → mm
    if T_path_tip is not None:
        E[:3, 3] = np.asarray(T_path_tip, dtype=float)[:3, 3]
    return [
        string_message("TipCovariance", json.dumps(text, separators=(",", ":")), timestamp),
        transform_message("TipUncertaintyToPath", E, timestamp),
    ]


def _pose(poses: Mapping[str, MarkerPose], name: str | None) -> np.ndarray | None:
    if name is None:
        return None
    p = poses.get(name)
    return p.T_cam_marker if p is not None and p.has_pose else None


def tracking_messages(
    poses: Mapping[str, MarkerPose],
    roles: Mapping[str, str],
    timestamp: float,
    *,
    T_tool_tip: np.ndarray | None = None,
    T_ct_patient: np.ndarray | None = None,
    T_path_tip: np.ndarray | None = None,
    guidance: Mapping[str, Any] | None = None,
    tip_covariance: np.ndarray | None = None,
) -> list[Any]:
    """The messages of one tracked frame, following the convention in the module docstring.

    ``roles`` maps a role (``tool``, ``patient``, ``digitizer``) to a marker name; markers
    without a role are sent as ``<Name>ToCamera``.  ``timestamp`` [s since 1970].
    ``guidance`` is a JSON-able mapping (its ``"status"`` entry, if any, is also sent as
    ``GuidanceStatus``).  ``tip_covariance``: the tip's covariance in ``path`` (3×3) [m²],
    sent by :func:`uncertainty_messages`.  All transforms in metres; the messages carry mm.
    """
    msgs: list[Any] = []
    role_of = {marker: role for role, marker in roles.items()}
    for marker, pose in poses.items():
        role = role_of.get(marker)
        frame = ROLE_FRAMES.get(role, role.capitalize()) if role else marker
        if pose.has_pose:
            msgs.append(transform_message(f"{frame}ToCamera", pose.T_cam_marker, timestamp))
        msgs.append(string_message(f"{frame}Status", MarkerStatus(pose.status).value, timestamp))
    T_cam_ref = _pose(poses, roles.get("patient"))
    T_cam_tool = _pose(poses, roles.get("tool"))
    T_cam_dig = _pose(poses, roles.get("digitizer"))
    if T_cam_ref is not None:
        T_ref_cam = invert(T_cam_ref)
        if T_cam_tool is not None:
            T_ref_tool = T_ref_cam @ T_cam_tool
            msgs.append(transform_message("ToolToReference", T_ref_tool, timestamp))
            if T_tool_tip is not None:
                msgs.append(transform_message("TipToReference", T_ref_tool @ T_tool_tip, timestamp))
        if T_cam_dig is not None:
            msgs.append(transform_message("DigitizerToReference", T_ref_cam @ T_cam_dig, timestamp))
    if T_tool_tip is not None:
        msgs.append(transform_message("TipToTool", T_tool_tip, timestamp))
    if T_ct_patient is not None:
        msgs.append(transform_message("ReferenceToCT", T_ct_patient, timestamp))
    if T_path_tip is not None:
        msgs.append(transform_message("TipToPath", T_path_tip, timestamp))
    if guidance is not None:
        if "status" in guidance:
            msgs.append(string_message("GuidanceStatus", str(guidance["status"]), timestamp))
        text = json.dumps(guidance, allow_nan=False, separators=(",", ":"), default=str)
        msgs.append(string_message("Guidance", text, timestamp))
    if tip_covariance is not None:
        msgs.extend(uncertainty_messages(tip_covariance, timestamp, T_path_tip))
    return msgs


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
        _require_pyigtl()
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
    "string_message",
    "tracking_messages",
    "transform_message",
    "uncertainty_messages",
]
