"""``dentnav plan check PLAN.json``: every clearance of an implant plan.

Exit status 0 when every clearance meets its margin, 1 when one does not (unless
``--override``, which accepts the plan explicitly and exits 0 with a warning), 2 on
a malformed plan.  Margins may be changed with ``--nerve-margin-mm`` etc.

``--json`` keys: ``plan`` (path), ``safe``, ``overridden``, ``margins_mm`` (``nerve``,
``root``, ``implant``), ``min_clearance_mm``, ``violations`` (count), ``clearances``
(list of ``implant``, ``structure``, ``kind``, ``distance_mm``, ``margin_mm``, ``ok``,
``depth_mm``, ``closest_implant_mm``, ``closest_structure_mm``), ``warnings``,
``implants`` (``site``, ``tooth``, ``diameter_mm``, ``length_mm``, ``drill_depth_mm``,
``entry_mm``, ``apex_mm``).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from dentnav.cli._io import emit_json
from planning.plan import ImplantPlan
from planning.safety import check


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("plan", metavar="PLAN.json", help="implant plan file")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument(
        "--override", action="store_true", help="accept a plan below a margin explicitly (exit 0)"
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
    changes = {
        k: getattr(args, f"{k}_margin_mm") / 1000.0
        for k in ("nerve", "root", "implant")
        if getattr(args, f"{k}_margin_mm") is not None
    }
    margins = dataclasses.replace(plan.safety.margins, **changes)
    report = check(plan, margins)
    if not report.safe and args.override:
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
        emit_json({"plan": str(args.plan), **report.to_dict(), "implants": implants})
    else:
        for c in report.clearances:
            print(c.describe())
        for w in report.warnings:
            print(f"warning: {w}")
        print(
            "plan is safe"
            if report.safe
            else f"plan is UNSAFE: {len(report.violations)} clearance(s) below margin"
            + (" — accepted by --override" if args.override else "")
        )
    if not report.safe:
        if args.override:
            print("dentnav: warning: unsafe plan accepted by --override", file=sys.stderr)
            return 0
        return 1
    return 0
