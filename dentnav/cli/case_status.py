"""``dentnav case status DIR``: which procedure steps are done, pending or invalidated, and
where the procedure resumes.  No patient identifiers are printed.

``--json`` keys: ``directory``, ``case_id``, ``created``, ``n_fiducials``, ``ct``,
``plan`` (bool), ``steps`` (list of ``number``, ``id``, ``title``, ``state``,
``revision``, ``completed_at``), ``next_step`` (``number``, ``id``, ``title`` or null),
``records`` (``tracking``, ``drilling`` counts), ``entries``, ``warnings``.
``--recover`` sets corrupted journal files aside (moved to ``quarantine/``, never
deleted) and continues from the last good state.
"""

from __future__ import annotations

import argparse

from dentnav.cli._io import emit_json
from planning.case import Case

MARK = {"done": "✔", "pending": "·", "invalidated": "✗"}


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("directory", metavar="DIR", help="case directory")
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.add_argument(
        "--recover",
        action="store_true",
        help="set corrupted journal files aside and resume from the last good one",
    )


def run(args: argparse.Namespace) -> int:
    case = Case.open(args.directory, recover=args.recover)
    summary = {"directory": str(case.directory), **case.summary()}
    if args.json:
        emit_json(summary)
        return 0
    print(f"case {case.case_id}  ({len(case.entries)} journal entries)")
    for s in summary["steps"]:
        extra = f"  (done {s['revision']}×)" if s["revision"] > 1 else ""
        print(f"  {MARK[s['state']]} {s['number']:>2} {s['title']:<40} {s['state']}{extra}")
    nxt = summary["next_step"]
    rec = summary["records"]
    print(
        f"next: {nxt['number']} {nxt['title']}"
        if nxt
        else f"all steps done; records: {rec['tracking']} tracking, {rec['drilling']} drilling"
    )
    for w in summary["warnings"]:
        print(f"warning: {w}")
    return 0
