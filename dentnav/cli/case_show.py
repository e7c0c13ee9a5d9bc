"""``dentnav case show DIR``: the whole case for the clinician and the engineer.

Patient (identifier, name, birth date and age, sex, notes — hidden with
``--no-patient``), CT reference, the plan (per implant: site, diameter, length,
drilling depth, entry/apex in mm; fiducials; safety verdict and smallest clearance
per structure kind), each step's state and key figures (marker, tip and RMS, point,
FRE), where the procedure resumes, the records and any warnings.

``--json`` keys: those of ``dentnav case status --json`` plus ``patient`` (object or
null), ``plan`` (the plan file content or null), ``safety`` (``dentnav plan check``
report or null; ``verdict`` safe / unsafe / incomplete), ``ct_found`` (whether the CT
folder is there; null when the case names none) and ``results`` (step id → result, for
steps currently done).  A CT folder that is gone gives a warning on stderr.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from dentnav.cli._io import emit_json
from dentnav.cli.case_status import MARK
from planning.case import Case
from planning.procedure import StepState

#: How the safety verdict reads in the text output.
VERDICT = {"safe": "safe", "unsafe": "UNSAFE", "incomplete": "INCOMPLETE (not all checked)"}


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("directory", metavar="DIR", help="case directory")
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.add_argument(
        "--no-patient",
        action="store_true",
        help="leave out patient identifiers (name, ID, birth date, notes)",
    )


def _mm(v: Any) -> str:
    return "[" + ", ".join(f"{x:.2f}" for x in v) + "]"


def key_figures(step: str, result: dict[str, Any]) -> str:
    """A short text of the numbers that matter in a step result."""
    if step.startswith("recognise_"):
        return f"marker {result['marker']}"
    if step.startswith("calibrate_"):
        return f"tip {_mm(result['tip_mm'])} mm, RMS {result['rms_mm']:.3f} mm"
    if step.startswith("digitize_plm"):
        return f"point {_mm(result['point_mm'])} mm (patient marker)"
    if step == "registration":
        return f"FRE {result['fre_mm']:.3f} mm"
    return ""


def ct_folder(case: Case) -> tuple[Path | None, bool | None]:
    """The case's CT folder (a relative path is taken from the case directory) and whether
    it is there and holds files; ``(None, None)`` when the case names no CT folder."""
    if not case.ct.path:
        return None, None
    path = Path(case.ct.path)
    if not path.is_absolute():
        path = case.directory / path
    try:
        found = path.is_dir() and any(p.is_file() for p in path.iterdir())
    except OSError:
        found = False
    return path, found


def run(args: argparse.Namespace) -> int:
    case = Case.open(args.directory)
    report = case.plan.check() if case.plan is not None else None
    ct_path, ct_found = ct_folder(case)
    if ct_found is False:
        print(
            f"dentnav: warning: the case's CT folder {ct_path} is gone or empty: its slices "
            "cannot be shown, nor the plan checked against it",
            file=sys.stderr,
        )
    results = {
        sid: case.state.results[sid]
        for sid, st in case.state.state.items()
        if st is StepState.DONE and not (args.no_patient and sid == "patient_information")
    }
    patient = None if args.no_patient or case.patient is None else case.patient.to_dict()
    if args.json:
        emit_json(
            {
                "directory": str(case.directory),
                **case.summary(),
                "patient": patient,
                "plan": case.plan.to_dict() if case.plan else None,
                "safety": report.to_dict() if report else None,
                "ct_found": ct_found,
                "results": results,
            }
        )
        return 0
    print(f"case     {case.case_id}  created {case.meta['created']}")
    if patient is not None:
        age = case.patient.age_years
        born = f"born {patient['birth_date']} ({age} y)" if patient["birth_date"] else "born ?"
        print(
            f"patient  ID {patient['patient_id']} · {patient['name'] or '(no name)'} · {born} · "
            f"sex {patient['sex']}"
        )
        if patient["notes"]:
            print(f"         notes: {patient['notes']}")
    elif case.patient is None:
        print("patient  not entered yet (step 2)")
    ct = case.ct
    print(
        f"CT       series {ct.series_uid or '?'}"
        + (f"  ({ct.path})" if ct.path else "")
        + ("  MISSING: folder gone or empty" if ct_found is False else "")
    )
    if case.plan is None:
        print("plan     none attached")
    else:
        for imp in case.plan.implants:
            print(
                f"plan     {imp.fdi.label}: Ø {imp.diameter * 1e3:.2f} × {imp.length * 1e3:.2f} mm, "
                f"drill {imp.drill_depth * 1e3:.2f} mm, entry {_mm(imp.entry * 1e3)} "
                f"apex {_mm(imp.apex * 1e3)} mm"
            )
        names = case.plan.fiducial_names
        mins = ", ".join(
            f"{k} {report.min_clearance(k) * 1e3:.2f} mm"
            for k in ("nerve", "root", "implant")
            if any(c.kind == k for c in report.clearances)
        )
        print(
            f"         fiducials {names[0]}..{names[-1]}; safety "
            f"{VERDICT[report.verdict]}" + (f", min clearance {mins}" if mins else "")
        )
        for what in (*report.placement, *report.unchecked):
            print(f"         {what}")
    for st in case.status():
        figures = (
            key_figures(st.spec.id, case.state.results[st.spec.id])
            if st.state is StepState.DONE
            else ""
        )
        print(
            f"  {MARK[st.state.value]} {st.spec.number:>2} {st.spec.title:<38} "
            f"{st.state.value:<11} {figures}"
        )
    nxt = case.next_step
    print(f"next     {nxt.number} {nxt.title}" if nxt else "next     tracking / drilling")
    recs = case.records
    if recs:
        kinds = [r.result["kind"] for r in recs]
        print(
            f"records  {kinds.count('tracking')} tracking, {kinds.count('drilling')} drilling "
            f"(last {recs[-1].time})"
        )
    for w in case.warnings:
        print(f"warning: {w}")
    return 0
