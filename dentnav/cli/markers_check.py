"""``dentnav markers check [FILE...]``: how well a set of marker designs is told apart.

Without files the default T, L and Seven markers are checked; ``--with-defaults`` adds
them to the given files.  Output: a table per design (LEDs, smallest segment gap,
segment pairs breaking the "≥ 5 mm apart" rule, identifiable views with 0/1/2 hidden
LEDs), a table per pair (segment-signature gap, best rigid-fit RMS fully visible, with
and without LED facing, and with hidden LEDs) and the ambiguous views, then a verdict.

``--json`` prints :func:`navigation.markers.design.check_to_dict` (lengths in mm): keys
``verdict``, ``ambiguous``, ``config``, ``designs`` and ``pairs``.  ``--strict`` exits 1
when any view is ambiguous.
"""

from __future__ import annotations

import argparse
import math

from dentnav.cli._io import emit_json

#: Most hidden LEDs a view may have in the analysis (``DesignCheckConfig.max_hidden``).
MAX_HIDDEN = 5
#: Largest --confusable-mm [mm].
MAX_CONFUSABLE_MM = 20.0


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="*", metavar="FILE", help="marker JSON files")
    parser.add_argument(
        "--with-defaults", action="store_true", help="also check against the T, L, Seven"
    )
    parser.add_argument(
        "--hidden", type=int, default=2, help="analyse views with up to N hidden LEDs (2)"
    )
    parser.add_argument(
        "--confusable-mm",
        type=float,
        default=1.0,
        help="fits closer than this RMS are confusions (default 1.0 mm)",
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument(
        "--strict", action="store_true", help="exit with status 1 if any view is ambiguous"
    )


def run(args: argparse.Namespace) -> int:
    from navigation.markers.design import (
        DesignCheckConfig,
        check_designs,
        check_to_dict,
        format_check,
    )
    from navigation.markers.geometry import default_markers, load_marker
    from planning.errors import InputError

    if not 0 <= args.hidden <= MAX_HIDDEN:
        raise InputError(field="--hidden", value=args.hidden, expected=f"0 to {MAX_HIDDEN} LEDs")
    if not (math.isfinite(args.confusable_mm) and 0.0 < args.confusable_mm <= MAX_CONFUSABLE_MM):
        raise InputError(
            field="--confusable-mm",
            value=args.confusable_mm,
            expected=f"an RMS > 0 and ≤ {MAX_CONFUSABLE_MM:g} mm",
        )
    markers = [load_marker(f) for f in args.files]
    if not markers or args.with_defaults:
        markers = default_markers() + markers
    names = [m.name for m in markers]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(
            field="FILE", value=f"marker name(s) {dup} used twice", expected="unique names"
        )
    safe = max(3.0, args.confusable_mm)
    config = DesignCheckConfig(
        confusable_rms_m=args.confusable_mm / 1000.0,
        safe_rms_m=safe / 1000.0,
        max_hidden=args.hidden,
    )
    check = check_designs(markers, config)
    if args.json:
        emit_json(check_to_dict(check))
    else:
        print(format_check(check))
    return 1 if args.strict and check.ambiguous else 0
