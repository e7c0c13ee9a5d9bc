"""``dentnav markers check [FILE...]``: how well a set of marker designs is told apart.

Without files the default T, L and Seven markers are checked; ``--with-defaults`` adds
them to the given files.  Output: a table per design (LEDs, smallest segment gap,
segment pairs breaking the "≥ 5 mm apart" rule, identifiable views with 0/1/2 hidden
LEDs), a table per pair (segment-signature gap, best rigid-fit RMS fully visible, with
and without LED facing, and with hidden LEDs) and the ambiguous views, then a verdict.

Then each design's predicted tool-tip error (West & Maurer 2004,
:mod:`navigation.markers.tip_error`) at ``--tip-offset-mm`` from its LED centroid with
``--led-noise-mm`` of isotropic LED noise: tip along the normal, in the plane (worst, best).

And the mounting chosen for a site (:func:`navigation.markers.design_mounting.mounting_at_offset`):
the design face-on ``--distance-mm`` from the Bumblebee2 rig, a site ``--tip-offset-mm``
across its column in its plane, the stereo camera's ``--centroid-noise-px``: the tilt about
the column with the smallest predicted tip error, against face-on.

``--json`` prints :func:`navigation.markers.design.check_to_dict` (lengths in mm): keys
``verdict``, ``ambiguous``, ``config``, ``designs``, ``pairs``, ``tip_error`` (per design:
``along_normal_mm``, ``in_plane_worst_mm``, ``in_plane_best_mm``, ``offset_mm``,
``led_noise_mm``) and ``mounting`` (per design: ``tilt_deg``, ``tip_error_mm``,
``face_on_mm``, ``distance_mm``, ``centroid_noise_px``).  ``--strict`` exits 1 when any view
is ambiguous.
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
    parser.add_argument(
        "--tip-offset-mm", type=float, default=100.0, metavar="MM",
        help="tool tip distance from the LED centroid for the predicted tip error (100 mm)",
    )  # fmt: skip
    parser.add_argument(
        "--led-noise-mm", type=float, default=0.1, metavar="MM",
        help="isotropic per-axis LED localisation noise for the tip error (0.1 mm)",
    )  # fmt: skip
    parser.add_argument(
        "--distance-mm", type=float, default=550.0, metavar="MM",
        help="camera distance of the marker for the chosen mounting (550 mm)",
    )  # fmt: skip
    parser.add_argument(
        "--centroid-noise-px", type=float, default=0.1, metavar="PX",
        help="per-image LED centroid noise for the chosen mounting (0.1 px)",
    )  # fmt: skip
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
    from navigation.markers.design_mounting import mounting_at_offset
    from navigation.markers.geometry import default_markers, load_marker
    from navigation.markers.tip_error import tip_error
    from navigation.vision.camera import bumblebee2
    from planning.errors import InputError

    if not 0 <= args.hidden <= MAX_HIDDEN:
        raise InputError(field="--hidden", value=args.hidden, expected=f"0 to {MAX_HIDDEN} LEDs")
    if not (math.isfinite(args.confusable_mm) and 0.0 < args.confusable_mm <= MAX_CONFUSABLE_MM):
        raise InputError(
            field="--confusable-mm",
            value=args.confusable_mm,
            expected=f"an RMS > 0 and ≤ {MAX_CONFUSABLE_MM:g} mm",
        )
    for flag, v, hi in (("--tip-offset-mm", args.tip_offset_mm, 1000.0),
                        ("--led-noise-mm", args.led_noise_mm, 10.0)):  # fmt: skip
        if not (math.isfinite(v) and 0.0 <= v <= hi):
            raise InputError(field=flag, value=v, expected=f"0–{hi:g} mm")
    if not (math.isfinite(args.distance_mm) and 100.0 <= args.distance_mm <= 5000.0):
        raise InputError(field="--distance-mm", value=args.distance_mm, expected="100–5000 mm")
    if not (math.isfinite(args.centroid_noise_px) and 0.0 < args.centroid_noise_px <= 5.0):
        raise InputError(
            field="--centroid-noise-px", value=args.centroid_noise_px, expected="0–5 px"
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
    tips = [tip_error(m, args.tip_offset_mm / 1000.0, args.led_noise_mm / 1000.0) for m in markers]
    rig = bumblebee2()
    mounts = {
        m.name: mounting_at_offset(m, rig, args.distance_mm / 1000.0,
                                   max(args.tip_offset_mm, 1.0) / 1000.0, args.centroid_noise_px)
        for m in markers
    }  # fmt: skip
    if args.json:
        out = check_to_dict(check)
        out["tip_error"] = {
            t.name: {
                "along_normal_mm": t.along_normal * 1e3,
                "in_plane_worst_mm": t.in_plane_worst * 1e3,
                "in_plane_best_mm": t.in_plane_best * 1e3,
                "offset_mm": args.tip_offset_mm,
                "led_noise_mm": args.led_noise_mm,
            }
            for t in tips
        }
        out["mounting"] = {
            name: {
                "tilt_deg": math.degrees(mt.tilt),
                "tip_error_mm": mt.tip_error * 1e3,
                "face_on_mm": mt.face_on_error * 1e3,
                "distance_mm": args.distance_mm,
                "centroid_noise_px": args.centroid_noise_px,
            }
            for name, mt in mounts.items()
        }
        emit_json(out)
    else:
        print(format_check(check))
        print(
            f"\npredicted tip error, RMS (West & Maurer), tip {args.tip_offset_mm:g} mm from the "
            f"LED centroid, LED noise {args.led_noise_mm:g} mm:"
        )
        print(f"  {'design':<10}{'along normal':>14}{'in plane, worst':>18}{'best':>10}")
        for t in tips:
            print(f"  {t.name:<10}{t.along_normal * 1e3:>11.3f} mm"
                  f"{t.in_plane_worst * 1e3:>15.3f} mm{t.in_plane_best * 1e3:>7.3f} mm")  # fmt: skip
        print(
            f"\nmounting for a site {args.tip_offset_mm:g} mm across the column, "
            f"{args.distance_mm:g} mm from the camera, {args.centroid_noise_px:g} px:"
        )
        for name, mt in mounts.items():
            print(f"  {name:<10}tilt {math.degrees(mt.tilt):+5.0f}°  {mt.tip_error * 1e3:.3f} mm"
                  f"  (face-on {mt.face_on_error * 1e3:.3f} mm)")  # fmt: skip
    return 1 if args.strict and check.ambiguous else 0
