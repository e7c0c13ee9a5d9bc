"""``dentnav serve``: one streaming session, built once, then stepped frame by frame.

:class:`ServeSession` holds what a run sets up — the guidance (when the transform chain is
known), the OpenIGTLink server, the recorder — and the :class:`Pacer` (real-time pacing and the
end of the run); :meth:`ServeSession.step` handles one pose frame (guidance, stream, record,
tally) and :meth:`ServeSession.close` releases everything and returns the run's summary.
"""

from __future__ import annotations

import math
import sys
import time
from collections import Counter
from typing import Any

from dentnav.cli._serve_source import OpenedSource, ServeOptions
from navigation.markers.pose import MarkerPose
from navigation.tracking.pose_source import PoseFrame


def make_guide(chain_info: dict[str, Any] | None) -> Any:
    """A ``navigation.guidance.guide.Guide`` from a chain description in mm
    (``SimScene.chain_info``), or ``None`` without one."""
    from navigation.guidance.guide import guide_from_mm

    return guide_from_mm(chain_info)


def guidance_json(g: Any) -> dict[str, Any]:
    """A ``navigation.guidance.guide.Guidance`` in output units (mm, degrees), JSON-able."""
    out: dict[str, Any] = {"status": g.status.value, "valid": bool(g.valid)}
    f = g.figures
    if f is not None:
        for key in ("lateral", "depth", "remaining", "apex_deviation", "apex_lateral",
                    "entry_lateral"):  # fmt: skip
            v = getattr(f, key)
            out[f"{key}_mm"] = None if v is None else v * 1000.0
        out["angle_deg"] = math.degrees(f.angle)
    out["age_ms"] = None if g.age is None else g.age * 1000.0
    return out


def _reader(source: Any) -> Any:
    """The recording reader behind a replay source, or ``None``."""
    return getattr(source, "reader", None) or getattr(
        getattr(source, "frames", None), "reader", None
    )


def chain_info(source: Any) -> dict[str, Any] | None:
    """The transform chain (mm) the source knows: the simulated scene's, or a recording's."""
    scene = getattr(source, "scene", None)
    if scene is not None:
        return scene.chain_info()
    reader = _reader(source)
    return reader.meta.get("info", {}).get("chain") if reader is not None else None


def _record_json(rec: Any) -> dict[str, Any]:
    """A ``RecordingSummary`` as the serve summary's ``record`` entry."""
    return {
        "path": str(rec.path),
        "records": rec.records,
        "dropped": rec.dropped,
        "bytes": rec.bytes,
    }


class Pacer:
    """Real-time pacing and the end of a run.

    ``--duration`` is wall-clock time from the start of streaming, whatever the source: a
    paced frame is sent at its timestamp's offset from the first frame (and not at all when
    that is past the end); an unpaced one as soon as it is read, until the time is up.
    ``--frames`` stops after that many frames.
    """

    def __init__(self, paced: bool, duration: float | None, max_frames: int | None) -> None:
        self.paced = paced
        self.duration = math.inf if duration is None else duration
        self.max_frames = max_frames
        self.start()

    def start(self) -> None:
        """Streaming starts now (after waiting for a client)."""
        self.t_start = time.monotonic()
        self.wall0 = time.time()
        self.t0: float | None = None

    def elapsed(self) -> float:
        """Wall time since :meth:`start` [s]."""
        return time.monotonic() - self.t_start

    def admit(self, timestamp: float) -> float | None:
        """Wait until the frame of ``timestamp`` is due; its send time (host clock [s since
        1970]), or ``None`` when the run is over."""
        if self.t0 is None:
            self.t0 = timestamp
        rel = timestamp - self.t0
        if self.paced:
            if rel >= self.duration:
                return None
            delay = rel - self.elapsed()
            if delay > 0:
                time.sleep(delay)
        if self.elapsed() >= self.duration:
            return None
        return self.wall0 + rel if self.paced or timestamp < 1e9 else timestamp

    def more(self, frames: int) -> bool:
        """Whether another frame should be read after ``frames``."""
        if self.max_frames is not None and frames >= self.max_frames:
            return False
        return self.elapsed() < self.duration


class ServeSession:
    """One ``serve`` run: set up by :meth:`open`, stepped per frame, summarised by :meth:`close`."""

    def __init__(self, opened: OpenedSource, opts: ServeOptions) -> None:
        self.source = opened.source
        self.opts = opts
        self.pacer = Pacer(opened.paced, opts.duration, opts.max_frames)
        self.guide: Any = None
        self.server: Any = None
        self.recorder: Any = None
        self.frames = 0
        self.record_error: str | None = None
        self.status_counts: dict[str, Counter[str]] = {}
        self.guidance_counts: Counter[str] = Counter()

    def open(self) -> None:
        """Guidance, server and recorder; then wait for a client (``--wait-client``)."""
        from navigation.tracking.igtl_server import IGTLServer

        opts = self.opts
        info = chain_info(self.source)
        self.guide = make_guide(info)
        self.server = IGTLServer(opts.host, opts.port)
        if opts.record:
            from navigation.tracking.recording import Recorder

            meta = {"source": opts.source_argv, "roles": opts.roles, "command": "dentnav serve"}
            if info:
                meta["chain"] = info
            self.recorder = Recorder(
                opts.record, frames=opts.keep_frames, codec=opts.frame_codec, info=meta
            )
        host, port = self.server.address[:2]
        print(f"dentnav serve: OpenIGTLink on {host}:{port} (Ctrl-C to stop)", file=sys.stderr)
        if opts.wait_client:
            self.server.wait_for_client(opts.wait_client)
        self.pacer.start()

    def _guidance(self, pf: PoseFrame) -> tuple[Any, dict[str, Any] | None]:
        if self.guide is None:
            return None, None
        roles = self.opts.roles
        patient = pf.poses.get(roles["patient"]) or MarkerPose.missing(roles["patient"])
        tool = pf.poses.get(roles["tool"]) or MarkerPose.missing(roles["tool"])
        g = self.guide.update(patient, tool, pf.timestamp)
        self.guidance_counts[g.status.value] += 1
        return g, guidance_json(g)

    def step(self, pf: PoseFrame) -> bool:
        """Stream, record and count one frame; ``False`` when the run is over."""
        from navigation.tracking.igtl_messages import tracking_messages

        stamp = self.pacer.admit(pf.timestamp)
        if stamp is None:
            return False
        g, gj = self._guidance(pf)
        if self.server.clients:  # build messages only for someone
            chain = self.guide.chain if self.guide is not None else None
            self.server.send(
                tracking_messages(
                    pf.poses,
                    self.opts.roles,
                    stamp,
                    T_tool_tip=chain.T_tool_tip if chain is not None else None,
                    T_ct_patient=chain.T_ct_patient if chain is not None else None,
                    T_path_tip=g.T_path_tip if g is not None and g.valid else None,
                    guidance=gj,
                )
            )
        if self.recorder is not None:
            self.recorder.record_pose_frame(pf, guidance=gj)
        for name, pose in pf.poses.items():
            self.status_counts.setdefault(name, Counter())[pose.status.value] += 1
        self.frames += 1
        return self.pacer.more(self.frames)

    def close(self) -> dict[str, Any]:
        """Close the source, recorder and server; the run's summary (JSON-able)."""
        elapsed = self.pacer.elapsed()
        self.source.close()
        rec = self.recorder.close() if self.recorder is not None else None
        self.record_error = rec.error if rec is not None else None
        stats = self.server.stats if self.server is not None else None
        address = (
            self.server.address if self.server is not None else (self.opts.host, self.opts.port)
        )
        if self.server is not None:
            self.server.close()
        reader = _reader(self.source)
        return {
            "frames": self.frames,
            "duration_s": elapsed,
            "rate_hz": self.frames / elapsed if elapsed > 0 else None,
            "host": address[0],
            "port": address[1],
            "clients_accepted": stats.clients_accepted if stats else 0,
            "batches_sent": stats.sent if stats else 0,
            "batches_dropped": stats.dropped if stats else 0,
            "clients_stalled": stats.clients_stalled if stats else 0,
            "status_counts": {k: dict(v) for k, v in self.status_counts.items()},
            "guidance_counts": dict(self.guidance_counts) if self.guide is not None else None,
            "record": None if rec is None else _record_json(rec),
            "replay_problem": getattr(reader, "problem", None),
        }


__all__ = ["Pacer", "ServeSession", "chain_info", "guidance_json", "make_guide"]
