"""``dentnav serve``: its options checked once, and the pose source they name, opened.

:func:`check_options` turns the parsed flags into :class:`ServeOptions` (every malformed flag
is one :class:`planning.errors.InputError` naming it; flags the chosen source ignores are
warned about on stderr).  :func:`open_source` opens the source and checks that the marker
roles (``--tool``, ``--patient``, ``--digitizer``) name markers it can report.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any, NamedTuple

from planning.errors import FileAccessError, FileFormatError, InputError

#: ``--source`` kind → number of arguments after it.
SOURCE_ARGS = {"sim": 0, "replay": 1, "video": 2, "ndi": 1}
#: Largest ``--stray``: more reflections than this per image is not an IR scene.
MAX_STRAY = 100
#: Frames of a simulation without ``--frames`` (never reached).
ENDLESS = 2**62


class ServeOptions(NamedTuple):
    """The checked flags of one ``serve`` run.

    Attributes:
        kind: the ``--source`` kind (``sim``, ``replay``, ``video``, ``ndi``).
        rest: its arguments (file names, cameras).
        roles: role (``tool``, ``patient``, ``digitizer``) → marker name.
        host: address to bind.
        port: TCP port (0: any free).
        duration: ``--duration`` [wall s] or ``None``.
        max_frames: ``--frames`` or ``None``.
        paced: pace sim, replay and video files by their timestamps (no ``--fast``).
        rate: simulated frame rate [Hz].
        stray: simulated stray reflections per image.
        seed: simulation noise seed.
        record: the ``.dnrec`` to write, or ``None``.
        keep_frames: record the stereo images (``--record`` without ``--no-frames``).
        frame_codec: how recorded images are stored (``spots``, ``zlib``, ``raw``).
        retrack: replay: re-run the tracker on the recorded images.
        rig: the rig YAML (video, replay ``--retrack``), or ``None``.
        wait_client: wait up to this long for a client before starting [s].
    """

    kind: str
    rest: list[str]
    roles: dict[str, str]
    host: str
    port: int
    duration: float | None
    max_frames: int | None
    paced: bool
    rate: float
    stray: int
    seed: int
    record: str | None
    keep_frames: bool
    frame_codec: str
    retrack: bool
    rig: str | None
    wait_client: float

    @property
    def source_argv(self) -> list[str]:
        """``--source`` as given."""
        return [self.kind, *self.rest]


class OpenedSource(NamedTuple):
    """A pose source ready to read: ``paced`` by its timestamps (sim, replay and video files
    unless ``--fast``), ``live`` (cameras, NDI: they pace themselves)."""

    source: Any
    paced: bool
    live: bool


def _positive(value: float | None, flag: str, unit: str = "") -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise InputError(field=flag, value=value, expected=f"a positive number{unit}")


def _warn(text: str) -> None:
    print(f"dentnav serve: warning: {text}", file=sys.stderr)


def check_options(args: argparse.Namespace) -> ServeOptions:
    """Check every flag of ``serve`` before anything is opened.

    Args:
        args: the parsed command line.

    Returns:
        The typed options of the run.

    Raises:
        InputError: a malformed flag (named, with its value and what is accepted).
        FileAccessError: ``--record`` exists or has no directory, ``--rig`` is missing.
    """
    _positive(args.duration, "--duration", " of seconds")
    _positive(args.rate, "--rate", " [Hz]")
    if args.frames is not None and args.frames < 1:
        raise InputError(field="--frames", value=args.frames, expected="a number of frames ≥ 1")
    if not 0 <= args.port <= 65535:
        raise InputError(field="--port", value=args.port, expected="0..65535 (0 = any free)")
    if not 0 <= args.stray <= MAX_STRAY:
        raise InputError(field="--stray", value=args.stray, expected=f"0..{MAX_STRAY} per image")
    if args.seed < 0:
        raise InputError(field="--seed", value=args.seed, expected="an integer ≥ 0")
    if not (math.isfinite(args.wait_client) and args.wait_client >= 0):
        raise InputError(
            field="--wait-client", value=args.wait_client, expected="a number of seconds ≥ 0"
        )
    kind, rest = args.source[0], list(args.source[1:])
    if kind not in SOURCE_ARGS:
        raise InputError(field="--source", value=kind, expected="sim, replay, video or ndi")
    if len(rest) != SOURCE_ARGS[kind]:
        raise InputError(
            field="--source",
            value=" ".join(args.source),
            expected=f"{kind} with {SOURCE_ARGS[kind]} argument(s)",
        )
    roles = {"tool": args.tool, "patient": args.patient, "digitizer": args.digitizer}
    seen: dict[str, str] = {}
    for role, name in roles.items():
        if name in seen:
            raise InputError(
                field=f"--{role}",
                value=name,
                expected=f"a marker other than --{seen[name]}'s (one marker per role)",
            )
        seen[name] = role
    if args.retrack and kind != "replay":
        _warn("--retrack is used only with --source replay; ignored")
    if args.rig and kind in ("sim", "ndi"):
        _warn(f"--rig is not used by --source {kind}; ignored")
    if args.no_frames and not args.record:
        _warn("--no-frames without --record; ignored")
    _check_paths(args)
    return ServeOptions(
        kind=kind,
        rest=rest,
        roles=roles,
        host=args.host,
        port=args.port,
        duration=args.duration,
        max_frames=args.frames,
        paced=not args.fast,
        rate=args.rate,
        stray=args.stray,
        seed=args.seed,
        record=args.record,
        keep_frames=bool(args.record) and not args.no_frames,
        frame_codec=args.frame_codec,
        retrack=args.retrack,
        rig=args.rig,
        wait_client=args.wait_client,
    )


def _check_paths(args: argparse.Namespace) -> None:
    """``--record`` a new file in an existing directory, ``--rig`` an existing file."""
    if args.record:
        record = Path(args.record)
        if record.exists():
            raise FileAccessError(
                field="--record", value=str(record), expected="a file that does not exist yet"
            )
        if not record.absolute().parent.is_dir():
            raise FileAccessError(
                field="--record", value=str(record), expected="a file in an existing directory"
            )
    if args.rig and not Path(args.rig).is_file():
        raise FileAccessError(field="--rig", value=args.rig, expected="an existing rig YAML file")


def _default_names() -> list[str]:
    from navigation.markers.geometry import default_markers

    return [m.name for m in default_markers()]


def check_roles(roles: dict[str, str], names: list[str], what: str) -> None:
    """Refuse a role that names none of the markers the source reports.

    Args:
        roles: role → marker name (``--tool``, ``--patient``, ``--digitizer``).
        names: the markers the source reports.
        what: those markers, in words, for the message.

    Raises:
        InputError: naming the flag, its value and the valid choices.
    """
    for role, name in roles.items():
        if name not in names:
            raise InputError(
                field=f"--{role}", value=name, expected=f"one of {', '.join(names)} ({what})"
            )


def _tracked(frames: Any, keep: bool, rig_path: str | None) -> Any:
    """The tracker, with the default markers, over a frame source."""
    from navigation.markers.geometry import default_markers
    from navigation.tracking.pose_source import TrackerPoseSource
    from navigation.tracking.tracker import Tracker
    from navigation.vision.camera import bumblebee2

    rig = _load_rig(rig_path) if rig_path else bumblebee2()
    return TrackerPoseSource(frames, Tracker(rig, default_markers()), keep)


def _load_rig(path: str) -> Any:
    from navigation.vision.rig_io import load_rig

    return load_rig(path)


def _open(opts: ServeOptions) -> OpenedSource:
    paced = opts.paced
    if opts.kind == "sim":
        from navigation.sim.scene import simulated_pose_source

        check_roles(opts.roles, _default_names(), "the simulated markers")
        src = simulated_pose_source(
            opts.roles,
            n_frames=opts.max_frames or ENDLESS,
            fps=opts.rate,
            stray=opts.stray,
            seed=opts.seed,
            keep_frames=opts.keep_frames,
        )
        return OpenedSource(src, paced, False)
    if opts.kind == "replay":
        from navigation.tracking.replay import RecordingFrameSource, RecordingPoseSource

        if opts.retrack:
            check_roles(opts.roles, _default_names(), "the tracker's markers")
            from navigation.tracking.replay import RecordingReader

            if not RecordingReader(opts.rest[0]).has_frames:
                raise InputError(
                    field="--retrack",
                    value=opts.rest[0],
                    expected="a recording with its images (this one was made with --no-frames)",
                )
            frames = RecordingFrameSource(opts.rest[0])
            return OpenedSource(_tracked(frames, opts.keep_frames, opts.rig), paced, False)
        return OpenedSource(RecordingPoseSource(opts.rest[0]), paced, False)
    if opts.kind == "video":
        from navigation.vision.video_source import VideoStereoSource

        if not opts.rig:
            raise InputError(field="--rig", value=None, expected="the rig YAML of the two cameras")
        check_roles(opts.roles, _default_names(), "the tracker's markers")
        _load_rig(opts.rig)  # a bad rig file fails before the cameras are opened
        frames = VideoStereoSource(opts.rest[0], opts.rest[1])
        live = bool(frames.live)
        src = _tracked(frames, opts.keep_frames, opts.rig)
        return OpenedSource(src, paced and not live, live)  # cameras pace themselves
    from navigation.tracking.ndi_source import NDIPoseSource

    path = Path(opts.rest[0])
    if not path.is_file():
        raise FileAccessError(field="ndi config", value=str(path), expected="an existing JSON file")
    try:
        cfg = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"not JSON ({exc})", path=path) from None
    src = NDIPoseSource(cfg)
    return OpenedSource(src, False, True)


def _reported_names(source: Any) -> tuple[list[str], str]:
    """The marker names a recording or an NDI tracker reports (empty when it cannot tell)."""
    reader = getattr(source, "reader", None)
    if reader is not None:
        first = reader.first_sample()
        return (list(first.markers) if first is not None else []), "the markers in the recording"
    return list(getattr(source, "names", None) or []), "the NDI tools"


def open_source(opts: ServeOptions) -> OpenedSource:
    """Open the pose source of ``--source``.

    Args:
        opts: the checked options.

    Returns:
        The source and how to pace it.  A recording or NDI tracker whose markers the roles do
        not name is closed again and refused (:class:`InputError`).
    """
    opened = _open(opts)
    if opts.kind == "ndi" or (opts.kind == "replay" and not opts.retrack):
        try:
            names, what = _reported_names(opened.source)
            if names:
                check_roles(opts.roles, names, what)
        except BaseException:
            opened.source.close()
            raise
    return opened


__all__ = ["OpenedSource", "ServeOptions", "check_options", "check_roles", "open_source"]
