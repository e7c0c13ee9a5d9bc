"""``dentnav case new DIR``: create a patient case (paper IV, step 2 when patient data is given).

Patient data comes from ``--from PATIENT.json`` (keys ``patient_id``, ``name``,
``birth_date``, ``sex``, ``notes``) and/or the flags, which override the file.  With
``--plan`` the plan is copied into the case after its safety check (an unsafe plan is
refused unless ``--override``); ``--ct`` reads the DICOM series to record its UID and
checks it is the one the plan refers to.  ``--json`` prints the case status (see
``dentnav case status``) — never the patient identifiers.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from dentnav.cli._io import emit_json
from planning.case import Case
from planning.errors import FileAccessError, FileFormatError, InputError
from planning.patient import FIELDS, PatientInfo
from planning.plan import CTReference, ImplantPlan
from planning.safety import require_safe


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
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise FileFormatError(f"not valid JSON ({exc})", path=path) from None
        if not isinstance(data, dict):
            raise FileFormatError(
                field="patient", value=type(data).__name__, expected="a JSON object", path=path
            )
    for key in FIELDS:
        value = getattr(args, key, None)
        if value is not None:
            data[key] = value
    if not data:
        return None
    if "patient_id" not in data:
        raise InputError(
            field="--patient-id",
            value="missing",
            expected="a patient identifier when patient data is given",
        )
    return PatientInfo.from_dict(data)


def run(args: argparse.Namespace) -> int:
    patient = patient_from_args(args)
    plan = ImplantPlan.load(args.plan) if args.plan else None
    if plan is not None:
        report = require_safe(plan, override=args.override)
        if report.overridden:
            print(
                f"dentnav: warning: plan accepted by --override with {len(report.violations)} "
                "clearance(s) below margin",
                file=sys.stderr,
            )
    ct = None
    if args.ct:
        from planning.dicom import read_dicom_series

        volume = read_dicom_series(args.ct)
        if plan is not None and plan.ct.series_uid and plan.ct.series_uid != volume.series_uid:
            raise InputError(
                field="--ct",
                value=f"series {volume.series_uid}",
                expected=f"the plan's CT series {plan.ct.series_uid}",
            )
        ct = CTReference(volume.series_uid, str(Path(args.ct).resolve()))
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
