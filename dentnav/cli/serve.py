"""``dentnav serve``: track and stream the poses to 3D Slicer / PLUS clients over OpenIGTLink.

Sources (``--source``):

- ``sim`` (default): the simulated Bumblebee2 rig watching a moving handpiece marker, a
  patient-reference marker and a resting digitizer, tracked image by image at ``--rate``;
- ``replay FILE``: a recording (``--record`` of an earlier run), at its recorded pace; the
  recorded marker results, or with ``--retrack`` the tracker re-run on its images;
- ``video LEFT RIGHT``: two cameras (``0 1``, ``/dev/video0 ...``) or two video files,
  tracked with the rig of ``--rig``;
- ``ndi CONFIG.json``: an NDI tracker (scikit-surgerynditracker configuration as JSON).

Streams the transforms and status STRINGs of :mod:`navigation.tracking.igtl_server` (``ToolToReference``,
``PatientToCamera``, ``ToolStatus``...) at tracking rate, optionally records the session
(``--record FILE``), and at the end prints a JSON summary with ``--json``: ``frames``,
``duration_s``, ``rate_hz``, ``host``, ``port``, ``clients_accepted``, ``batches_sent``,
``batches_dropped``, ``clients_stalled``, ``status_counts`` (marker → status → frames),
``guidance_counts`` (guidance status → frames, or null), ``record`` (``path``, ``records``,
``dropped``, ``bytes`` or null), ``replay_problem``.

With the simulated scene (and when replaying a recording of it) the transform chain of paper
eq. 1 is known — the simulation's ground-truth tip calibration and registration, as if both
had been perfect — so ``TipToPath``, ``TipToTool``, ``ReferenceToCT``, ``TipToReference`` and
the guidance figures are streamed and recorded too.  ``TipToPath`` is sent only in frames
where the guidance is valid (both markers tracked, fresh, accepted status).  Other sources
stream the marker transforms and status only.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

from dentnav.cli._io import emit_json
from navigation.sim.scene import DEFAULT_ROLES, simulated_pose_source
from planning.errors import FileAccessError, FileFormatError, InputError
from planning.se3 import from_mm

# --- CLI -------------------------------------------------------------------------------------


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default loopback)")
    parser.add_argument("--port", type=int, default=18944, help="TCP port (default 18944)")
    parser.add_argument(
        "--source",
        nargs="+",
        default=["sim"],
        metavar="ARG",
        help="sim | replay FILE | video LEFT RIGHT | ndi CONFIG.json (default sim)",
    )
    parser.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    parser.add_argument("--rate", type=float, default=48.0, help="sim frame rate [Hz]")
    parser.add_argument("--fast", action="store_true", help="do not pace sim/replay in real time")
    parser.add_argument("--record", metavar="FILE", help="record the session (.dnrec)")
    parser.add_argument("--no-frames", action="store_true", help="record poses without images")
    parser.add_argument("--retrack", action="store_true", help="replay: re-run the tracker")
    parser.add_argument("--rig", metavar="RIG.yaml", help="video: the stereo rig calibration")
    parser.add_argument("--tool", default=DEFAULT_ROLES["tool"], help="handpiece marker name")
    parser.add_argument("--patient", default=DEFAULT_ROLES["patient"], help="reference marker")
    parser.add_argument("--digitizer", default=DEFAULT_ROLES["digitizer"], help="digitizer marker")
    parser.add_argument("--stray", type=int, default=2, help="sim: stray reflections per image")
    parser.add_argument("--seed", type=int, default=0, help="sim: noise seed")
    parser.add_argument(
        "--wait-client",
        type=float,
        default=0.0,
        metavar="S",
        help="wait up to S seconds for a client before starting",
    )
    parser.add_argument("--json", action="store_true", help="print a JSON summary at the end")


def _positive(value: float | None, field: str) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise InputError(field=field, value=value, expected="a positive number")


def _open_source(args: argparse.Namespace, roles: dict[str, str], keep: bool) -> tuple[Any, bool]:
    """(pose source, pace by its timestamps?); a live source (cameras, NDI) paces itself."""
    kind, rest = args.source[0], args.source[1:]
    want = {"sim": 0, "replay": 1, "video": 2, "ndi": 1}
    if kind not in want:
        raise InputError(field="--source", value=kind, expected="sim, replay, video or ndi")
    if len(rest) != want[kind]:
        raise InputError(
            field="--source",
            value=" ".join(args.source),
            expected=f"{kind} with {want[kind]} argument(s)",
        )
    if kind == "sim":
        n = math.ceil(args.duration * args.rate) if args.duration else 2**62
        src = simulated_pose_source(
            roles, n_frames=n, fps=args.rate, stray=args.stray, seed=args.seed, keep_frames=keep
        )
        return src, not args.fast
    if kind == "replay":
        from navigation.tracking.replay import RecordingFrameSource, RecordingPoseSource

        if args.retrack:
            from navigation.markers.geometry import default_markers
            from navigation.tracking.pose_source import TrackerPoseSource
            from navigation.tracking.tracker import Tracker
            from navigation.vision.camera import bumblebee2

            rig = _load_rig(args.rig) if args.rig else bumblebee2()
            frames = RecordingFrameSource(rest[0])
            return TrackerPoseSource(frames, Tracker(rig, default_markers()), keep), not args.fast
        return RecordingPoseSource(rest[0]), not args.fast
    if kind == "video":
        from navigation.markers.geometry import default_markers
        from navigation.tracking.pose_source import TrackerPoseSource
        from navigation.tracking.tracker import Tracker
        from navigation.vision.video_source import VideoStereoSource

        if not args.rig:
            raise InputError(field="--rig", value=None, expected="the rig YAML of the two cameras")
        rig = _load_rig(args.rig)
        frames = VideoStereoSource(rest[0], rest[1])
        paced_files = not frames.live and not args.fast  # cameras pace themselves
        return TrackerPoseSource(frames, Tracker(rig, default_markers()), keep), paced_files
    from navigation.tracking.ndi_source import NDIPoseSource

    path = Path(rest[0])
    if not path.is_file():
        raise FileAccessError(field="ndi config", value=str(path), expected="an existing JSON file")
    try:
        cfg = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"not JSON ({exc})", path=path) from None
    return NDIPoseSource(cfg), False


def _load_rig(path: str) -> Any:
    from navigation.vision.rig_io import load_rig

    return load_rig(path)


def _chain() -> Any:
    """``navigation.guidance.chain`` when it exists (TipToPath), else ``None``."""
    try:
        from navigation.guidance import chain
    except ImportError:
        return None
    return chain


def _guide(chain_info: dict[str, Any] | None) -> Any:
    """A ``navigation.guidance.guide.Guide`` from a chain description in mm (``SimScene.chain_info``)."""
    if not chain_info:
        return None
    from navigation.guidance.chain import TransformChain
    from navigation.guidance.guide import Guide

    try:
        chain = TransformChain(
            from_mm(chain_info["T_ct_path"]),
            from_mm(chain_info["T_ct_patient"]),
            from_mm(chain_info["T_tool_tip"]),
        )
        return Guide(chain, float(chain_info["planned_depth_mm"]) / 1000.0)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(
            field="chain",
            value=str(exc),
            expected="T_ct_path, T_ct_patient, T_tool_tip (4×4, mm) and planned_depth_mm",
        ) from None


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


def _chain_info(args: argparse.Namespace, source: Any) -> dict[str, Any] | None:
    scene = getattr(source, "scene", None)
    if scene is not None:
        return scene.chain_info()
    reader = getattr(source, "reader", None) or getattr(
        getattr(source, "frames", None), "reader", None
    )
    if reader is not None:
        return reader.meta.get("info", {}).get("chain")
    return None


def _problem(source: Any) -> str | None:
    reader = getattr(source, "reader", None) or getattr(
        getattr(source, "frames", None), "reader", None
    )
    return getattr(reader, "problem", None)


def run(args: argparse.Namespace) -> int:
    from navigation.markers.pose import MarkerPose
    from navigation.tracking.igtl_server import IGTLServer, tracking_messages

    _positive(args.duration, "--duration")
    _positive(args.rate, "--rate")
    roles = {"tool": args.tool, "patient": args.patient, "digitizer": args.digitizer}
    keep = bool(args.record) and not args.no_frames
    source, paced = _open_source(args, roles, keep)
    recorder = None
    server = None
    counts: dict[str, Counter[str]] = {}
    guidance_counts: Counter[str] = Counter()
    frames = 0
    guide = None
    t_start = time.monotonic()
    try:
        chain_info = _chain_info(args, source)
        guide = _guide(chain_info)
        server = IGTLServer(args.host, args.port)
        if args.record:
            from navigation.tracking.recording import Recorder

            info = {"source": args.source, "roles": roles, "command": "dentnav serve"}
            if chain_info:
                info["chain"] = chain_info
            recorder = Recorder(args.record, frames=keep, info=info)
        print(
            f"dentnav serve: OpenIGTLink on {server.address[0]}:{server.address[1]} "
            "(Ctrl-C to stop)",
            file=sys.stderr,
        )
        if args.wait_client:
            server.wait_for_client(args.wait_client)
        t_start = time.monotonic()
        wall0 = time.time()
        t0 = None
        live = args.source[0] == "ndi" or bool(getattr(getattr(source, "frames", None), "live", 0))
        for pf in source:
            if t0 is None:
                t0 = pf.timestamp
            rel = pf.timestamp - t0
            if args.duration is not None and rel >= args.duration:
                break
            if paced:
                delay = rel - (time.monotonic() - t_start)
                if delay > 0:
                    time.sleep(delay)
            stamp = wall0 + rel if paced or pf.timestamp < 1e9 else pf.timestamp
            g = gj = None
            if guide is not None:
                patient = pf.poses.get(roles["patient"]) or MarkerPose.missing(roles["patient"])
                tool = pf.poses.get(roles["tool"]) or MarkerPose.missing(roles["tool"])
                g = guide.update(patient, tool, pf.timestamp)
                gj = guidance_json(g)
                guidance_counts[g.status.value] += 1
            if server.clients:  # build messages only for someone
                server.send(
                    tracking_messages(
                        pf.poses,
                        roles,
                        stamp,
                        T_tool_tip=guide.chain.T_tool_tip if guide is not None else None,
                        T_ct_patient=guide.chain.T_ct_patient if guide is not None else None,
                        T_path_tip=g.T_path_tip if g is not None and g.valid else None,
                        guidance=gj,
                    )
                )
            if recorder is not None:
                recorder.record_pose_frame(pf, guidance=gj)
            for name, pose in pf.poses.items():
                counts.setdefault(name, Counter())[pose.status.value] += 1
            frames += 1
            if live and time.monotonic() - t_start >= (args.duration or math.inf):
                break  # live sources: --duration is wall-clock time
    except KeyboardInterrupt:
        print("dentnav serve: interrupted", file=sys.stderr)
    finally:
        elapsed = time.monotonic() - t_start
        source.close()
        summary_rec = recorder.close() if recorder is not None else None
        stats = server.stats if server is not None else None
        address = server.address if server is not None else (args.host, args.port)
        if server is not None:
            server.close()
    problem = _problem(source)
    if problem:
        print(f"dentnav serve: warning: {problem}", file=sys.stderr)
    if summary_rec is not None and summary_rec.error:
        print(f"dentnav serve: recording error: {summary_rec.error}", file=sys.stderr)
    if args.json:
        emit_json(
            {
                "frames": frames,
                "duration_s": elapsed,
                "rate_hz": frames / elapsed if elapsed > 0 else None,
                "host": address[0],
                "port": address[1],
                "clients_accepted": stats.clients_accepted if stats else 0,
                "batches_sent": stats.sent if stats else 0,
                "batches_dropped": stats.dropped if stats else 0,
                "clients_stalled": stats.clients_stalled if stats else 0,
                "status_counts": {k: dict(v) for k, v in counts.items()},
                "guidance_counts": dict(guidance_counts) if guide is not None else None,
                "record": None
                if summary_rec is None
                else {
                    "path": str(summary_rec.path),
                    "records": summary_rec.records,
                    "dropped": summary_rec.dropped,
                    "bytes": summary_rec.bytes,
                },
                "replay_problem": problem,
            }
        )
    return 0
