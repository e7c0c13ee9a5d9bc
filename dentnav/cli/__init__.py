"""The ``dentnav`` command line.

Each command lives in its own module under ``dentnav.cli`` with two functions,
``configure(parser)`` (add arguments) and ``run(args) -> int``.  Only the module of
the command being run is imported, so ``dentnav --help`` stays fast and a command
never pays for torch or PyBullet it does not use.

Errors: any :class:`planning.errors.DentnavError` (and ``OSError``) is printed as a
single line ``dentnav: error: ...`` on stderr with exit status 2; no traceback.  SIGTERM is
handled as Ctrl-C (``KeyboardInterrupt``): a command prints what it prints when interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from dentnav.cli._signals import sigterm_as_interrupt
from planning.errors import DentnavError

#: command path → (module, one-line help).  Append new commands here.
COMMANDS: dict[tuple[str, ...], tuple[str, str]] = {
    ("markers", "check"): (
        "dentnav.cli.markers_check",
        "how well a set of marker designs is told apart",
    ),
    ("track",): ("dentnav.cli.track", "identify markers in a recorded stereo image pair"),
    ("bench", "tracking"): (
        "dentnav.cli.bench_tracking",
        "tracking pipeline throughput and accuracy",
    ),
    ("calibrate", "stereo"): (
        "dentnav.cli.calibrate_stereo",
        "stereo rig calibration from chessboard image pairs",
    ),
    ("bench", "controller"): (
        "dentnav.cli.bench_controller",
        "control tick of the drill-axis QP vs pink (daqp, osqp)",
    ),
    ("serve",): ("dentnav.cli.serve", "stream tracked poses over OpenIGTLink (3D Slicer, PLUS)"),
    ("navigate",): ("dentnav.cli.navigate", "live navigation station in the browser (WebSocket)"),
    ("case", "new"): ("dentnav.cli.case_new", "create a patient case directory"),
    ("case", "show"): ("dentnav.cli.case_show", "show a case: patient, plan, CT, step results"),
    ("case", "status"): ("dentnav.cli.case_status", "procedure steps done / pending, next step"),
    ("case", "step"): ("dentnav.cli.case_step", "apply the next operator event(s), save the step"),
    ("plan", "check"): ("dentnav.cli.plan_check", "clearances of an implant plan (JSON)"),
    ("phantom",): ("dentnav.cli.phantom", "write the synthetic jaw phantom (DICOM + plan)"),
    ("sample-data",): (
        "dentnav.cli.sample_data",
        "simulated rig, marker image pair and chessboard pairs to try track and calibrate on",
    ),
    ("pivot",): ("dentnav.cli.pivot", "tool-tip (pivot) calibration from recorded poses"),
    ("register",): ("dentnav.cli.register", "paired-point registration CT ↔ patient (FRE, TRE)"),
    ("campaign",): ("dentnav.cli.campaign", "accuracy campaign of simulated drilling"),
    ("demo",): ("dentnav.cli.demo", "the whole system simulated: procedure, drilling, report"),
    ("train", "recognizer"): (
        "dentnav.cli.train_recognizer",
        "train the neural marker recognizer (writes a weights file)",
    ),
    ("bench", "navigate"): ("dentnav.cli.bench_navigate", "live station speed: exposure → painted"),
    ("bench", "recognizer"): (
        "dentnav.cli.bench_recognizer",
        "neural vs geometric marker recognition on the same held-out frames",
    ),
}

GROUP_HELP = {
    "markers": "marker designs",
    "bench": "benchmarks (JSON)",
    "calibrate": "camera calibration",
    "case": "patient cases",
    "plan": "implant plans",
    "train": "train models",
}


def _build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dentnav",
        description="Optical-tracking navigation and robot-held drilling for dental implant surgery.",
    )
    from dentnav import __version__

    parser.add_argument("--version", action="version", version=f"dentnav {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    groups: dict[tuple[str, ...], argparse._SubParsersAction] = {(): sub}
    words = [a for a in argv if not a.startswith("-")]
    for path, (module_name, help_text) in COMMANDS.items():
        for depth in range(1, len(path)):
            prefix = path[:depth]
            if prefix not in groups:
                gp = groups[prefix[:-1]].add_parser(prefix[-1], help=GROUP_HELP.get(prefix[-1], ""))
                groups[prefix] = gp.add_subparsers(dest=f"command_{depth}", metavar="COMMAND")
                gp.set_defaults(_group_parser=gp)
        p = groups[path[:-1]].add_parser(path[-1], help=help_text, description=help_text)
        if tuple(words[: len(path)]) == path:
            module = importlib.import_module(module_name)
            module.configure(p)
            p.set_defaults(_run=module.run)
    return parser


def _broken_pipe() -> int:
    """The reader of stdout went away (``dentnav ... | head -1``): exit quietly.

    As the Python documentation advises (``signal``, "Note on SIGPIPE"): point stdout at
    ``os.devnull`` so the interpreter's final flush cannot raise again, no message.
    """
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout replaced by an object without a descriptor
        pass
    finally:
        os.close(devnull)
    return 1


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``dentnav`` console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = _build_parser(argv)
        args = parser.parse_args(argv)
        run = getattr(args, "_run", None)
        if run is None:
            (getattr(args, "_group_parser", None) or parser).print_help()
            return 2
        with sigterm_as_interrupt():  # kill / a service manager: as Ctrl-C
            status = int(run(args) or 0)
        sys.stdout.flush()  # a reader that went away (| head) shows here, not at exit
        return status
    except BrokenPipeError:
        return _broken_pipe()
    except DentnavError as exc:
        print(f"dentnav: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(
            f"dentnav: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "),
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print("dentnav: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
