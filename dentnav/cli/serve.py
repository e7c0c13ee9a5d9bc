"""``dentnav serve``: track and stream the poses to 3D Slicer / PLUS clients over OpenIGTLink.

Sources (``--source``):

- ``sim`` (default): the simulated Bumblebee2 rig watching a moving handpiece marker, a
  patient-reference marker and a resting digitizer, tracked image by image at ``--rate``;
- ``replay FILE``: a recording (``--record`` of an earlier run), at its recorded pace; the
  recorded marker results, or with ``--retrack`` the tracker re-run on its images;
- ``video LEFT RIGHT``: two cameras (``0 1``, ``/dev/video0 ...``) or two video files,
  tracked with the rig of ``--rig``;
- ``ndi CONFIG.json``: an NDI tracker (scikit-surgerynditracker configuration as JSON).

``--duration S`` stops after S seconds of wall-clock time, whatever the source and with or
without ``--fast``; ``--frames N`` after N frames.  SIGTERM stops it as Ctrl-C does (the
summary is still printed).  Recorded images are stored as their spots (``--frame-codec``,
:mod:`navigation.tracking.record_codec`): exact for the tracker at ≈ 0.24 MB per second.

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
import sys

from dentnav.cli._io import emit_json
from dentnav.cli._serve_session import ServeSession, guidance_json, make_guide
from dentnav.cli._serve_source import check_options, open_source
from navigation.sim.scene import DEFAULT_ROLES
from navigation.tracking.record_codec import CODECS

#: Kept for callers of the former private name.
_guide = make_guide


def configure(parser: argparse.ArgumentParser) -> None:
    """The flags of ``dentnav serve``."""
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default loopback)")
    parser.add_argument("--port", type=int, default=18944, help="TCP port (default 18944)")
    parser.add_argument(
        "--source",
        nargs="+",
        default=["sim"],
        metavar="ARG",
        help="sim | replay FILE | video LEFT RIGHT | ndi CONFIG.json (default sim)",
    )
    parser.add_argument(
        "--duration", type=float, default=None, metavar="S", help="stop after S wall seconds"
    )
    parser.add_argument("--frames", type=int, default=None, metavar="N", help="stop after N frames")
    parser.add_argument("--rate", type=float, default=48.0, help="sim frame rate [Hz]")
    parser.add_argument("--fast", action="store_true", help="do not pace sim/replay in real time")
    parser.add_argument("--record", metavar="FILE", help="record the session (.dnrec)")
    parser.add_argument("--no-frames", action="store_true", help="record poses without images")
    parser.add_argument(
        "--frame-codec",
        choices=CODECS,
        default="spots",
        help="recorded images: spots above gray level 15 (default; exact for the tracker, "
        "~2.8 kB a pair), zlib (every pixel, ~0.27 MB) or raw (0.6 MB)",
    )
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


def run(args: argparse.Namespace) -> int:
    """Check the flags, build the session once, then stream frame by frame until the end,
    ``--duration``, ``--frames``, Ctrl-C or SIGTERM; print the summary."""
    opts = check_options(args)
    session = ServeSession(open_source(opts), opts)
    try:
        session.open()
        for pf in session.source:
            if not session.step(pf):
                break
    except KeyboardInterrupt:
        print("dentnav serve: interrupted", file=sys.stderr)
    finally:
        summary = session.close()
    if summary["replay_problem"]:
        print(f"dentnav serve: warning: {summary['replay_problem']}", file=sys.stderr)
    if session.record_error:
        print(f"dentnav serve: recording error: {session.record_error}", file=sys.stderr)
    if args.json:
        emit_json(summary)
    return 0


__all__ = ["configure", "guidance_json", "run"]
