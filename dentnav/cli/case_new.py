"""``dentnav case new DIR``: create a patient case (paper IV, step 2 when patient data is given).

Patient data comes from ``--from PATIENT.json`` (keys ``patient_id``, ``name``,
``birth_date``, ``sex``, ``notes``) and/or the flags, which override the file.  With
``--plan`` the plan is copied into the case after its safety check (an unsafe plan is
refused unless ``--override``; so is a plan whose safety check is incomplete — no
safety structures, no nerve canal at a mandibular posterior site); ``--ct`` (else the
plan's own ``ct.path`` when found) reads the DICOM series, checks it is the one the plan
refers to and that every implant lies inside it (no override for that).  ``--json`` prints the case status (see
``dentnav case status``) — never the patient identifiers.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from dentnav.cli._io import emit_json, plan_ct
from planning.case import Case
from planning.errors import FileAccessError, FileFormatError, InputError
from planning.patient import FIELDS, PatientInfo
from planning.plan import CTReference, ImplantPlan
from planning.safety import require_safe

#: Most stent fiducials a case may have.
MAX_FIDUCIALS = 12


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("directory", metavar="DIR", help="new (or empty) case directory")
    parser.add_argument("--from", dest="from_json", metavar="JSON", help="patient information file")
    parser.add_argument("--patient-id", help="the clinic's patient identifier")
    parser.add_argument("--name", help="patient name")
    parser.add_argument("--birth-date", help="YYYY-MM-DD")
    parser.add_argument("--sex", help="F, M, O (other) or U (unknown)")
    parser.add_argument("--notes", help="free text")
    parser.add_argument("--plan", metavar="PLAN.json", help="implant plan to attach")
    parser.add_argument(
        "--override", action="store_true", help="accept a plan that violates a safety margin"
    )
    parser.add_argument("--ct", metavar="DIR", help="DICOM CT series the plan refers to")
    parser.add_argument("--n-fiducials", type=int, help="stent fiducials without a plan (3)")
    parser.add_argument("--json", action="store_true", help="print the status as JSON")


def patient_from_args(args: argparse.Namespace) -> PatientInfo | None:
    data: dict[str, str] = {}
    if args.from_json:
        path = Path(args.from_json)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise FileAccessError(f"cannot read {path}: {exc.strerror}") from None
        except UnicodeDecodeError:
            raise FileFormatError("not UTF-8 text; expected a JSON object", path=path) from None
        except json.JSONDecodeError as exc:
            raise FileFormatError(
                f"not valid JSON ({exc.msg}, line {exc.lineno})", path=path
            ) from None
        if not isinstance(data, dict):
            raise FileFormatError(
                field="patient", value=type(data).__name__, expected="a JSON object", path=path
            )
    flags = set()
    for key in FIELDS:
        value = getattr(args, key, None)
        if value is not None:
            data[key] = value
            flags.add(key)
    if not data:
        return None
    if "patient_id" not in data:
        raise InputError(
            field="--patient-id",
            value="missing",
            expected="a patient identifier when patient data is given",
        )
    try:
        return PatientInfo.from_dict(data)
    except InputError as exc:  # a flag's value: name the flag, not the field
        key = (exc.field or "").removeprefix("patient.")
        if key not in flags:
            raise
        kw = {"expected": exc.expected} | ({} if exc.value is None else {"value": exc.value})
        raise type(exc)(exc.detail, field="--" + key.replace("_", "-"), **kw) from None


def run(args: argparse.Namespace) -> int:
    patient = patient_from_args(args)
    if args.n_fiducials is not None and not 3 <= args.n_fiducials <= MAX_FIDUCIALS:
        raise InputError(
            field="--n-fiducials", value=args.n_fiducials, expected=f"3 to {MAX_FIDUCIALS}"
        )
    plan = ImplantPlan.load(args.plan) if args.plan else None
    ct = None
    if args.ct and plan is None:
        from planning.dicom import read_dicom_series

        volume = read_dicom_series(args.ct)
        ct = CTReference(volume.series_uid, str(Path(args.ct).resolve()))
    if plan is not None:
        volume, note = plan_ct(plan, args.plan, args.ct)
        if volume is not None:  # --ct, or the plan's own found beside the plan file
            ct = CTReference(volume.series_uid, str(Path(volume.source).resolve()))
        report = require_safe(plan, override=args.override, ct=volume)
        if note:
            print(f"dentnav: warning: {note}", file=sys.stderr)
        if report.overridden:
            what = (
                f"with {len(report.violations)} clearance(s) below margin"
                if report.violations
                else "with its safety incompletely checked (" + "; ".join(report.unchecked) + ")"
            )
            print(f"dentnav: warning: plan accepted by --override {what}", file=sys.stderr)
    case = Case.create(
        args.directory,
        patient=patient,
        plan=plan,
        ct=ct,
        n_fiducials=args.n_fiducials,
        override_unsafe=args.override,
    )
    if args.json:
        emit_json({"directory": str(case.directory), **case.summary()})
    else:
        nxt = case.next_step
        print(
            f"created case {case.case_id} in {case.directory}"
            + (f"; next step: {nxt.number} {nxt.title}" if nxt else "")
        )
    return 0
