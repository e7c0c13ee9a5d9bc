"""``dentnav plan check PLAN.json``: every clearance of an implant plan.

Exit status 0 when the plan is *safe*: every clearance checked and meeting its margin.
1 when it is *unsafe* (a clearance below its margin, an implant outside the CT or far
from every fiducial) or *incomplete* (no safety structures, or no nerve canal at a
mandibular posterior site: not checked, so not called safe); ``--override`` accepts a
plan below a margin or incompletely checked explicitly and exits 0 with a warning, never
an implant out of place.  2 on a malformed plan or CT.  Margins may be changed with
``--nerve-margin-mm`` etc.  The CT (``--ct DIR``, else the plan's own ``ct.path``,
relative to the plan file, when it exists) bounds where the implants may be.

``--json`` keys: ``plan`` (path), ``ct`` (the CT directory read, or null), ``safe``,
``verdict`` (``safe`` / ``unsafe`` / ``incomplete``), ``complete``, ``unchecked``,
``placement``, ``overridden``, ``margins_mm`` (``nerve``,
``root``, ``implant``), ``min_clearance_mm``, ``violations`` (count), ``clearances``
(list of ``implant``, ``structure``, ``kind``, ``distance_mm``, ``margin_mm``, ``ok``,
``depth_mm``, ``closest_implant_mm``, ``closest_structure_mm``), ``warnings``,
``implants`` (``site``, ``tooth``, ``diameter_mm``, ``length_mm``, ``drill_depth_mm``,
``entry_mm``, ``apex_mm``).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys

from dentnav.cli._io import emit_json, plan_ct
from planning.errors import InputError
from planning.plan import ImplantPlan
from planning.safety import check


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("plan", metavar="PLAN.json", help="implant plan file")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument(
        "--override",
        action="store_true",
        help="accept a plan below a margin or incompletely checked explicitly (exit 0)",
    )
    parser.add_argument(
        "--ct", metavar="DIR", help="DICOM CT of the plan (default: the plan's ct.path)"
    )
    for kind in ("nerve", "root", "implant"):
        parser.add_argument(
            f"--{kind}-margin-mm",
            type=float,
            metavar="MM",
            help=f"margin to {kind}s (default: the plan's)",
        )


def run(args: argparse.Namespace) -> int:
    plan = ImplantPlan.load(args.plan)
    changes = {}
    for k in ("nerve", "root", "implant"):
        value = getattr(args, f"{k}_margin_mm")
        if value is None:
            continue
        if not (math.isfinite(value) and 0.0 <= value <= 10.0):
            raise InputError(field=f"--{k}-margin-mm", value=value, expected="a margin 0–10 mm")
        changes[k] = value / 1000.0
    margins = dataclasses.replace(plan.safety.margins, **changes)
    volume, note = plan_ct(plan, args.plan, args.ct)
    report = check(plan, margins, volume)
    if note:
        report = dataclasses.replace(report, warnings=(*report.warnings, note))
    overridable = not report.safe and not report.placement
    if overridable and args.override:
        report = dataclasses.replace(report, overridden=True)
    if args.json:
        implants = [
            {
                "site": i.site,
                "tooth": i.fdi.label,
                "diameter_mm": i.to_dict()["diameter_mm"],
                "length_mm": i.to_dict()["length_mm"],
                "drill_depth_mm": i.to_dict()["drill_depth_mm"],
                "entry_mm": i.to_dict()["entry_mm"],
                "apex_mm": i.to_dict()["apex_mm"],
            }
            for i in plan.implants
        ]
        ct = None if volume is None else volume.source
        emit_json({"plan": str(args.plan), "ct": ct, **report.to_dict(), "implants": implants})
    else:
        for c in report.clearances:
            print(c.describe())
        for w in report.warnings:
            print(f"warning: {w}")
        print(report.describe() + (" — accepted by --override" if report.overridden else ""))
    if report.safe:
        return 0
    if report.overridden:
        what = "unsafe" if report.verdict == "unsafe" else "incompletely checked"
        print(f"dentnav: warning: {what} plan accepted by --override", file=sys.stderr)
        return 0
    if report.verdict == "incomplete":
        print(
            "dentnav: warning: plan safety not fully checked (" + "; ".join(report.unchecked) + ")",
            file=sys.stderr,
        )
    return 1
