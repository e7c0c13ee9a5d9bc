"""``dentnav demo``: the whole system with no arguments and no hardware.

Builds the synthetic jaw phantom (a DICOM CT with its implant plan), creates the patient
case, runs the paper's procedure (IV, 11 steps printed in order: install and recognise the
markers, pivot-calibrate the digitizer and the handpiece, digitize PLM1..3, register) by the
simulated operator — its events and the real tracker on the simulated stereo camera —
then drills freehand under the navigation display (a simulated hand) and, when robot mode
is installed (``robot.sim.campaign``), with the robot; writes a report directory::

    DIR/report.json      every figure: marker recognition, pivot RMS and spread, FRE and
                         TRE, the ground-truth errors, the final deviations per mode, timing
    DIR/views_*.png      the four views (top, front, lateral, 3D) after registration, at
                         the entry and at depth; DIR/dashboard_*.png the full display
    DIR/guidance/        the guidance as PNG frames and a video (guidance.avi)
    DIR/case/            the case (every step's result); DIR/phantom/ the CT and plan

``report.json`` keys: ``settings``, ``phantom``, ``case``, ``procedure`` (``steps``,
``recognition``, ``pivot``, ``digitized``, ``registration``, ``sim_time_s``,
``frames_rendered``), ``truth`` (errors against the simulation's ground truth),
``freehand`` (``deviations``, ``summary`` with ``entry_mm_mean`` … as ``dentnav
campaign``), ``robot`` (``available`` and its summary), ``images``, ``timing_s``.

The report is written into ``DIR.partial-XXXX`` and renamed to ``DIR`` only when complete:
an existing ``DIR`` is refused unless ``--force``; a failure (disk full, not writable)
leaves nothing behind; Ctrl-C keeps the partial directory with its case and prints how to
resume (``dentnav demo --resume DIR.partial-XXXX``): the completed steps are not redone.
"""

from __future__ import annotations

import argparse
import errno
import os
import shutil
import sys
import tempfile
from pathlib import Path

from dentnav.cli._demo_report import Settings, load_settings
from dentnav.cli._demo_session import DemoSession
from planning.errors import FileAccessError, InputError

MODES = ("freehand", "robot", "both")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.description = (
        "The whole system, simulated, with no hardware: the synthetic jaw phantom (DICOM CT\n"
        "and plan), the patient case, the paper's procedure (markers, pivot calibrations,\n"
        "PLM1..3, registration) through the simulated stereo camera and the tracker, then a\n"
        "freehand drilling under the navigation display and a robot-held drilling.  Writes\n"
        "DIR/report.json (every figure, mm and degrees), the four views as PNG after\n"
        "registration / at the entry / at depth, the guidance as PNG frames and a video,\n"
        "and the case.  Written to DIR.partial-XXXX, renamed to DIR when complete; Ctrl-C\n"
        "keeps the partial directory, resumable with --resume."
    )
    parser.epilog = (
        "examples:\n"
        "  dentnav demo                          # everything, report in ./dentnav-report\n"
        "  dentnav demo --out /tmp/r --force     # replace an existing report\n"
        "  dentnav demo --mode freehand --trials 3 --seed 7\n"
        "  dentnav demo --resume dentnav-report.partial-ab12cd   # after Ctrl-C\n"
    )
    parser.add_argument(
        "--out", default="dentnav-report", metavar="DIR",
        help="report directory (default: dentnav-report); refused if it exists",
    )  # fmt: skip
    parser.add_argument(
        "--mode", choices=MODES, default="both",
        help="drill freehand, with the robot, or both (default: both)",
    )  # fmt: skip
    parser.add_argument("--seed", type=int, default=0, help="seed of the whole simulation (0)")
    parser.add_argument(
        "--trials", type=int, default=1, metavar="N", help="drillings per mode (default: 1)"
    )
    parser.add_argument("--force", action="store_true", help="replace an existing DIR")
    parser.add_argument(
        "--quick", action="store_true",
        help="shorter motions and a brisk simulated surgeon (tests, CI)",
    )  # fmt: skip
    parser.add_argument(
        "--frames", type=int, default=40, metavar="N",
        help="frames of the guidance sequence/video (default: 40)",
    )  # fmt: skip
    parser.add_argument(
        "--resume", metavar="PARTIAL",
        help="continue an interrupted demo from its DIR.partial-XXXX directory (the other "
        "options are those of the interrupted run; --force may be added)",
    )  # fmt: skip


def _check_args(args: argparse.Namespace) -> None:
    if not 1 <= args.trials <= 100:
        raise InputError(field="--trials", value=args.trials, expected="1–100")
    if not 2 <= args.frames <= 2000:
        raise InputError(field="--frames", value=args.frames, expected="2–2000")


def _check_out(out: Path, force: bool) -> None:
    """Refuse an existing ``out`` (unless ``force``) or an unwritable parent."""
    if out.exists() and not force:
        raise FileAccessError(
            field="--out", value=str(out), expected="a new directory (it exists; use --force)"
        )
    if out.exists() and not out.is_dir():
        raise FileAccessError(field="--out", value=str(out), expected="a directory")
    parent = out.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FileAccessError(
            field="--out", value=str(out), expected=f"a creatable parent ({exc.strerror})"
        ) from None
    if not os.access(parent, os.W_OK | os.X_OK):
        raise FileAccessError(
            field="--out", value=str(out), expected=f"a writable parent directory ({parent})"
        )


def _partial(out: Path) -> Path:
    try:
        return Path(tempfile.mkdtemp(prefix=f"{out.name}.partial-", dir=out.parent))
    except OSError as exc:
        raise FileAccessError(
            field="--out", value=str(out), expected=f"a writable parent ({exc.strerror})"
        ) from None


def _publish(partial: Path, out: Path, force: bool) -> None:
    """Rename the finished ``partial`` to ``out`` (replacing it with ``force``)."""
    old = None
    if out.exists():
        if not force:
            raise FileAccessError(
                field="--out", value=str(out), expected="a new directory (it appeared meanwhile)"
            )
        old = Path(tempfile.mkdtemp(prefix=f"{out.name}.old-", dir=out.parent))
        os.replace(out, old / out.name)
    os.replace(partial, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _disk_error(exc: OSError, out: Path) -> FileAccessError:
    what = "no space left on device" if exc.errno == errno.ENOSPC else (exc.strerror or str(exc))
    where = exc.filename or out
    return FileAccessError(
        f"{what} while writing {where}; nothing was kept",
        field="--out",
        value=str(out),
        expected="a writable directory with free space",
    )


def run(args: argparse.Namespace) -> int:
    if args.resume:
        partial = Path(args.resume)
        settings, stages = load_settings(partial)
        if args.force:
            settings = Settings(**{**settings.to_dict(), "force": True})
        out = Path(settings.out)
        if "report" in stages:  # finished but not renamed
            _publish(partial, out, settings.force)
            print(f"dentnav demo: report in {out}")
            return 0
    else:
        _check_args(args)
        out = Path(args.out).absolute()
        _check_out(out, args.force)
        settings = Settings(
            str(out), args.mode, args.seed, args.trials, args.quick, args.force, args.frames
        )
        partial = _partial(out)
    try:
        report = DemoSession(partial, settings).run()
        _publish(partial, out, settings.force)
    except KeyboardInterrupt:
        case = partial / "case"
        where = ""
        if (case / "case.json").is_file():
            from planning.case import Case

            nxt = Case.open(case).next_step
            where = f" (case {case}: next step {nxt.number} {nxt.id})" if nxt else f" (case {case})"
        print(
            f"dentnav demo: interrupted{where}; resume with: dentnav demo --resume {partial}",
            file=sys.stderr,
        )
        return 130
    except OSError as exc:
        shutil.rmtree(partial, ignore_errors=True)
        if isinstance(exc, FileAccessError):
            raise
        raise _disk_error(exc, out) from None
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    _summary(report, out)
    return 0


def _summary(report: dict, out: Path) -> None:
    reg = report["procedure"]["registration"]
    lines = [f"dentnav demo: report in {out}/report.json"]
    lines.append(
        f"  registration: FRE {reg['fre_mm']:.3f} mm, predicted TRE at the entry "
        f"{reg['tre_entry_mm']:.3f} mm (true {report['truth']['registration']['tre_entry_mm']:.3f})"
    )
    for mode in ("freehand", "robot"):
        part = report.get(mode, {})
        summ = part.get("summary")
        if isinstance(summ, dict) and "entry_mm_mean" in summ:
            lines.append(
                f"  {mode}: entry {summ['entry_mm_mean']:.2f} mm, apex {summ['apex_mm_mean']:.2f}"
                f" mm, angle {summ['angle_deg_mean']:.2f}°, depth {summ['depth_mm_mean']:.2f} mm"
                f" (mean of {summ['trials']})"
            )
        else:
            lines.append(f"  {mode}: {part.get('reason') or part.get('error') or 'no result'}")
    lines.append(f"  total {report['timing_s']['total_s']:.1f} s")
    print("\n".join(lines))
