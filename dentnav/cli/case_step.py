"""``dentnav case step DIR``: walk a case's procedure one step at a time, from operator events
given on the command line and frames from a source.

Each call applies the operator event(s) of one step to the case made with ``dentnav case
new`` and saves the step (atomically); without ``--event`` the next step's event is taken.
Prints the step done and what is next, one line each.  Events (``--event``):

=======================  =========  ==========================================================
event                    steps      what it needs
=======================  =========  ==========================================================
``install-marker``       1          ``--mount TEXT`` (default: stent clamp)
``patient``              2          ``--patient-id`` (and ``--patient-name``, ``--birth-date``,
                                    ``--sex``, ``--notes``)
``recognise``            3–5        ``--marker patient|digitizer|handpiece``; frames until the
                                    marker is ok in k frames in a row
``pivot``                6–7        ``--marker digitizer|handpiece``; every ok pose of the
                                    frames is captured, then calibrated (eq. 3); the handpiece
                                    also needs its sleeve spin (``--spin REC.dnrec`` in replay)
``capture-plm``          8..        ``--name PLM<i>`` (the plan's fiducial name); the frames
                                    are averaged over a still window (eq. 2)
``accept-registration``  last       the paired-point registration, refused over the FRE gate
=======================  =========  ==========================================================

Sources (``--source``): ``replay REC.dnrec`` — the marker poses recorded in a ``.dnrec`` file
(``dentnav serve --record``), fed to the step in order; ``sim`` — the simulated operator
performs the step in the simulated world (``--seed``, ``--quick``), continuing its clock from
the case.  A pivot that is refused or a recording that ends before the step completes is an
error (exit 2) and leaves the step pending: record again and step again.
"""

from __future__ import annotations

import argparse
import functools
from dataclasses import replace
from pathlib import Path
from typing import Any

from planning.case import Case
from planning.errors import (
    CalibrationError,
    DigitizationError,
    FileAccessError,
    InputError,
    RegistrationError,
    TrackingError,
)
from planning.procedure import StepSpec

#: CLI event → the steps it serves (by id prefix)
EVENTS = {
    "install-marker": ("install_patient_marker",),
    "patient": ("patient_information",),
    "recognise": ("recognise_",),
    "pivot": ("calibrate_",),
    "capture-plm": ("digitize_plm",),
    "accept-registration": ("registration",),
}
#: --marker → role; the default marker of each role (the tracking result's key)
ROLES = {"patient": "patient", "digitizer": "digitizer", "handpiece": "tool"}
MARKERS = {"patient": "L", "digitizer": "Seven", "tool": "T"}
NEEDS_FRAMES = ("recognise", "pivot", "capture-plm")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.description = (
        "Apply the next operator event(s) to a case and save the step: one step per call.\n"
        "Events: " + ", ".join(EVENTS) + " (default: the next step's)."
    )
    parser.epilog = (
        "examples:\n"
        "  dentnav case step CASE --event install-marker\n"
        "  dentnav case step CASE --event recognise --marker patient --source replay rec.dnrec\n"
        "  dentnav case step CASE --event capture-plm --name PLM2 --source sim\n"
        "  dentnav case step CASE --source sim --quick        # whatever is next\n"
    )
    parser.add_argument("directory", metavar="DIR", help="case directory (dentnav case new)")
    parser.add_argument("--event", metavar="EVENT", help="operator event (default: the next)")
    parser.add_argument("--marker", metavar="ROLE", help="patient, digitizer or handpiece")
    parser.add_argument("--name", metavar="PLM", help="fiducial to digitize (capture-plm)")
    parser.add_argument("--mount", default="stent clamp", help="install-marker: where (text)")
    parser.add_argument("--patient-id", help="patient: the clinic's identifier")
    parser.add_argument("--patient-name", help="patient: full name")
    parser.add_argument("--birth-date", help="patient: YYYY-MM-DD")
    parser.add_argument("--sex", help="patient: F, M, O or U")
    parser.add_argument("--notes", help="patient: free text")
    parser.add_argument(
        "--source", nargs="+", metavar="KIND",
        help="where the frames come from: 'sim' or 'replay REC.dnrec'",
    )  # fmt: skip
    parser.add_argument("--spin", metavar="REC.dnrec", help="replay: the handpiece's sleeve spin")
    parser.add_argument("--seed", type=int, default=0, help="sim: seed of the world (0)")
    parser.add_argument("--quick", action="store_true", help="sim: shorter motions and windows")


# --- choosing the step ---------------------------------------------------------------------


def _event_of(spec: StepSpec) -> str:
    return next(e for e, prefixes in EVENTS.items() if spec.id.startswith(prefixes))


def _hint(case: Case, spec: StepSpec) -> str:
    """The flags that perform ``spec``, e.g. ``--event capture-plm --name PLM2``."""
    event, sid = _event_of(spec), spec.id
    if event in ("recognise", "pivot"):
        return f"--event {event} --marker {sid.split('_')[1]}"
    if event == "capture-plm":
        return f"--event {event} --name {case.plan.fiducial_names[int(sid[12:]) - 1]}"
    return f"--event {event}"


def _step(case: Case, args: argparse.Namespace) -> tuple[str, StepSpec]:
    """The CLI event and the step it applies to."""
    nxt = case.next_step
    event = args.event
    if event is None:
        if nxt is None:
            raise InputError(field="DIR", value="procedure complete",
                             expected="a case with a pending step (or --event to redo one)")  # fmt: skip
        event = _event_of(nxt)
    if event not in EVENTS:
        raise InputError(field="--event", value=event, expected="one of " + ", ".join(EVENTS))
    steps = [s for s in case.procedure.steps if s.id.startswith(EVENTS[event])]
    if args.marker is not None and event in ("recognise", "pivot"):
        steps = [s for s in steps if args.marker in ROLES and f"_{args.marker}_" in s.id]
        if not steps:
            ok = (
                "patient, digitizer or handpiece"
                if event == "recognise"
                else "digitizer or handpiece"
            )
            raise InputError(field="--marker", value=args.marker, expected=ok)
    if args.name is not None and event == "capture-plm":
        from navigation.procedure.session import plm_index

        try:
            steps = [case.procedure.spec(f"digitize_plm{plm_index(case, args.name)}")]
        except InputError as exc:
            raise InputError(field="--name", value=args.name, expected=exc.expected) from None
    pending = [s for s in steps if case.state.state[s.id].value != "done"]
    return event, (pending or steps)[0]


# --- sources ---------------------------------------------------------------------------------


def _source(args: argparse.Namespace, event: str, spec: StepSpec) -> tuple[str, Path | None]:
    if event not in NEEDS_FRAMES:
        return "none", None
    src = args.source
    if not src:
        raise InputError(field="--source", value="missing",
                         expected=f"sim, or replay REC.dnrec, for step {spec.number} {spec.id}")  # fmt: skip
    if src == ["sim"]:
        if args.spin is not None:
            raise InputError(field="--spin", value=args.spin, expected="only with --source replay")
        if args.seed < 0:
            raise InputError(field="--seed", value=args.seed, expected="an integer ≥ 0")
        return "sim", None
    if len(src) == 2 and src[0] == "replay":
        return "replay", _existing(src[1], "--source replay")
    raise InputError(field="--source", value=" ".join(src), expected="sim, or replay REC.dnrec")


def _existing(path: str, flag: str) -> Path:
    p = Path(path)
    if not p.is_file():
        raise FileAccessError(field=flag, value=path, expected="an existing .dnrec recording")
    return p


def _markers() -> dict[str, Any]:
    from navigation.markers.geometry import default_marker

    return {role: default_marker(name) for role, name in MARKERS.items()}


def _replay(session: Any, path: Path) -> Any:
    """Feed the recorded frames of ``path`` until a step completes; the last progress."""
    from navigation.tracking.replay import RecordingPoseSource

    progress, n = None, 0
    with RecordingPoseSource(path) as source:
        for frame in source:
            n += 1
            progress = session.track(frame)
            if progress.done is not None:
                break
    return progress, n


def _apply_replay(case: Case, event: str, spec: StepSpec, path: Path | None, args) -> Any:
    from navigation.procedure import events as ev
    from navigation.procedure.session import CALIBRATE, RECOGNISE, ProcedureSession

    session = ProcedureSession(case, _markers())
    if event == "install-marker":
        return session.handle(ev.InstallPatientMarker(args.mount))
    if event == "patient":
        return session.handle(ev.EnterPatient(_patient(args)))
    if event == "accept-registration":
        p = session.handle(ev.AcceptRegistration())
        if p.redo is not None:
            name = case.plan.fiducial_names[int(p.redo.removeprefix("digitize_plm")) - 1]
            raise RegistrationError(
                field="registration", value=p.refused,
                expected=f"a better fit: re-digitize {name} (--event capture-plm --name {name}),"
                " then --event accept-registration",
            )  # fmt: skip
        return p
    where = f"--source replay {path}"
    if event == "recognise":
        role = next(r for r, s in RECOGNISE.items() if s == spec.id)
        session.handle(ev.RecogniseMarker(role))
        p, n = _replay(session, path)
        if p is None or p.done is None:
            raise TrackingError(field=where, value=f"ended after {n} frames",
                                expected=f"marker {session.name(role)} recognised (ok in a row)")  # fmt: skip
        return p
    if event == "capture-plm":
        session.handle(ev.CapturePLM(f"PLM{spec.id.removeprefix('digitize_plm')}"))
        p, n = _replay(session, path)
        if p is None or p.done is None:
            raise DigitizationError(field=where, value=f"ended after {n} frames",
                                    expected="a still window of the digitizer on the bead")  # fmt: skip
        return p
    role = next(r for r, s in CALIBRATE.items() if s == spec.id)
    spin = None
    if role.value == "tool":
        if args.spin is None:
            raise InputError(field="--spin", value="missing",
                             expected="the sleeve-spin recording of the handpiece (step 7)")  # fmt: skip
        spin = _existing(args.spin, "--spin")
    session.handle(ev.StartPivot(role))
    _replay(session, path)
    p = session.handle(ev.FinishPivot())
    if p.refused is not None:
        raise CalibrationError(field=f"pivot ({where})", value=p.refused,
                               expected="a wider pivot: record it again and step again")  # fmt: skip
    if spin is None:
        return p
    session.handle(ev.StartSpin())
    _replay(session, spin)
    return session.handle(ev.FinishSpin())


@functools.lru_cache(maxsize=1)
def _phantom() -> Any:
    """The synthetic jaw phantom the simulated world is laid out around (built once)."""
    from planning.phantom import make_phantom

    return make_phantom()


def _apply_sim(case: Case, spec: StepSpec, args: argparse.Namespace) -> Any:
    from navigation.procedure.config import ProcedureConfig
    from navigation.sim.operator import OperatorConfig, SimulatedOperator
    from navigation.sim.patient_motion import PatientMotion
    from navigation.sim.world import SimWorld

    phantom = replace(_phantom(), plan=case.plan)
    world = SimWorld.default(args.seed, PatientMotion.typical(args.seed), phantom=phantom)
    quick = args.quick
    hands = OperatorConfig.quick(seed=args.seed) if quick else OperatorConfig(seed=args.seed)
    rules = ProcedureConfig.quick(seed=args.seed) if quick else ProcedureConfig(seed=args.seed)
    operator = SimulatedOperator(case, world, hands, rules)
    result = operator.perform(spec)
    return spec, result


def _patient(args: argparse.Namespace) -> Any:
    from planning.patient import PatientInfo

    if not args.patient_id:
        raise InputError(field="--patient-id", value="missing",
                         expected="the patient identifier (--event patient)")  # fmt: skip
    data = {"patient_id": args.patient_id}
    for key, value in (("name", args.patient_name), ("birth_date", args.birth_date),
                       ("sex", args.sex), ("notes", args.notes)):  # fmt: skip
        if value is not None:
            data[key] = value
    return PatientInfo.from_dict(data)


def run(args: argparse.Namespace) -> int:
    from dentnav.cli._demo_report import describe_step

    case = Case.open(args.directory)
    if case.plan is None:
        raise InputError(field="DIR", value="a case without a plan",
                         expected="a case made with dentnav case new --plan")  # fmt: skip
    event, spec = _step(case, args)
    kind, path = _source(args, event, spec)
    if kind == "sim":
        done, result = _apply_sim(case, spec, args)
    else:
        p = _apply_replay(case, event, spec, path, args)
        done, result = p.done, p.result
    print(describe_step(done, result).strip())
    nxt = case.next_step
    print("next: none, the procedure is complete (guidance ready)" if nxt is None else
          f"next: {nxt.number} {nxt.title} ({_hint(case, nxt)})")  # fmt: skip
    return 0
