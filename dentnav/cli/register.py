"""``dentnav register --ct FILE --patient FILE``: paired-point registration (F_reg, F_PLM1).

Both files hold the fiducials PLM1..PLMn in mm: N×3 whitespace text (optionally a name
before x y z) or JSON (a list of [x, y, z], ``{"points": [...], "names": [...]}``,
``{"PLM1": [x, y, z], ...}``, the ``fiducials.json`` that ``dentnav phantom`` writes, or an
implant plan, whose ``fiducials_mm`` are read).  When both files name their points, the
points are paired by name, whatever their order, and two different sets of names are
refused; otherwise they are paired by file order (with a warning when only one file has
names).

The registration is gated as the procedure gates it: an RMS FRE above ``--max-fre-mm``
(default 1 mm, the procedure's) is refused, naming the worst fiducial; ``--force`` accepts
it with a warning.  ``--target x,y,z`` (mm, CT frame; e.g. the implant apex) asks for
Fitzpatrick's predicted TRE, from ``--fle`` (RMS fiducial localisation error, 0–10 mm) or,
without it, from the FLE estimated from the FRE.

``--json`` keys: ``T_ct_patient`` (4×4, translation in mm), ``fre_mm`` (RMS),
``fre_per_fiducial_mm``, ``fiducials`` (names), ``worst_fiducial``, ``condition``
(σ1/σ2 of the CT fiducials), ``paired_by`` (``name`` / ``order``), ``max_fre_mm``,
``accepted`` (false only with ``--force`` over the gate), ``target_mm``, ``fle_mm``,
``fle_source`` (given / estimated), ``tre_predicted_mm`` (null without ``--target``).
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from dentnav.cli._io import emit_json, parse_vector_mm
from navigation.calibration.registration import (
    DEFAULT_MAX_FRE,
    Registration,
    load_named_points,
    pair_by_name,
)
from planning import se3
from planning.errors import DentnavError, InputError, RegistrationError

#: Largest accepted --fle [mm]: an RMS localisation error beyond it is no registration.
MAX_FLE_MM = 10.0
#: Largest accepted --max-fre-mm [mm].
MAX_GATE_MM = 100.0
#: Largest |coordinate| of --target [mm] (2 m: beyond, the numbers are not CT millimetres).
MAX_TARGET_MM = 2000.0


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ct", required=True, metavar="FILE", help="CT fiducials [mm]")
    parser.add_argument("--patient", required=True, metavar="FILE", help="digitized points [mm]")
    parser.add_argument("--target", metavar="X,Y,Z", help="target in CT [mm] for predicted TRE")
    parser.add_argument(
        "--fle", type=float, metavar="MM", help="RMS fiducial localisation error (0–10 mm)"
    )
    parser.add_argument(
        "--max-fre-mm",
        type=float,
        default=DEFAULT_MAX_FRE * 1000.0,
        metavar="MM",
        help=f"refuse an RMS FRE above this (default {DEFAULT_MAX_FRE * 1000.0:g} mm, "
        "the procedure's)",
    )
    parser.add_argument(
        "--force", action="store_true", help="accept a registration above --max-fre-mm"
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def _flag_error(exc: DentnavError) -> DentnavError:
    """``exc`` with the library's point-set names replaced by the flags that gave them."""
    if exc.field is None:
        return exc
    field = exc.field.replace("points_ct", "--ct fiducials").replace(
        "points_patient", "--patient points"
    )
    if field == exc.field:
        return exc
    kw = {"field": field, "expected": exc.expected}
    if exc.value is not None:
        kw["value"] = exc.value
    return type(exc)(exc.detail, **kw)


def _check_flags(args: argparse.Namespace) -> None:
    if args.fle is not None and not (math.isfinite(args.fle) and 0.0 <= args.fle <= MAX_FLE_MM):
        raise InputError(field="--fle", value=args.fle, expected=f"an RMS FLE 0–{MAX_FLE_MM:g} mm")
    gate = args.max_fre_mm
    if not (math.isfinite(gate) and 0.0 < gate <= MAX_GATE_MM):
        raise InputError(
            field="--max-fre-mm", value=gate, expected=f"an RMS FRE > 0 and ≤ {MAX_GATE_MM:g} mm"
        )


def run(args: argparse.Namespace) -> int:
    _check_flags(args)
    target = parse_vector_mm(args.target, "--target") if args.target else None
    if target is not None and np.max(np.abs(target)) * 1000.0 > MAX_TARGET_MM:
        raise InputError(
            field="--target",
            value=args.target,
            expected=f"CT coordinates in mm, each within ±{MAX_TARGET_MM:g} mm",
        )
    ct, ct_names = load_named_points(args.ct, field="--ct")
    patient, patient_names = load_named_points(args.patient, field="--patient")
    if len(patient) != len(ct):
        raise InputError(
            field="--patient",
            value=f"{len(patient)} points",
            expected=f"{len(ct)} points, one per --ct fiducial",
        )
    order = pair_by_name(ct_names, patient_names, "--ct fiducials", "--patient points")
    if order is not None:
        patient = patient[order]
        paired_by = "name"
    else:
        paired_by = "order"
        if (ct_names is None) != (patient_names is None):
            named, unnamed = ("--ct", "--patient") if ct_names else ("--patient", "--ct")
            print(
                f"dentnav: warning: {unnamed} gives no point names: its points are paired "
                f"with {named}'s by file order",
                file=sys.stderr,
            )
    names = ct_names or patient_names or tuple(f"PLM{i + 1}" for i in range(len(ct)))
    try:
        reg = Registration.fit(ct, patient, names)
    except DentnavError as exc:
        raise _flag_error(exc) from None
    max_fre = args.max_fre_mm / 1000.0
    accepted = reg.fre <= max_fre
    if not accepted:
        worst = reg.names[reg.worst]
        detail = (
            f"worst fiducial {worst}: {reg.fre_per_fiducial[reg.worst] * 1e3:.3f} mm; "
            f"re-digitize it, check the files pair the same fiducials"
            + (" (paired by file order)" if paired_by == "order" else "")
        )
        if not args.force:
            raise RegistrationError(
                detail + "; --force accepts it",
                field="FRE",
                value=f"{reg.fre * 1e3:.3f} mm RMS",
                expected=f"≤ --max-fre-mm {args.max_fre_mm:g} mm",
            )
        print(
            f"dentnav: warning: FRE {reg.fre * 1e3:.3f} mm RMS above --max-fre-mm "
            f"{args.max_fre_mm:g} mm accepted by --force ({detail})",
            file=sys.stderr,
        )
    fle = args.fle / 1000.0 if args.fle is not None else reg.estimated_fle()
    tre = reg.predicted_tre(target, fle) if target is not None else None
    out = {
        "T_ct_patient": se3.to_mm(reg.T_ct_patient),
        "fre_mm": reg.fre * 1000.0,
        "fre_per_fiducial_mm": reg.fre_per_fiducial * 1000.0,
        "fiducials": list(reg.names),
        "worst_fiducial": reg.names[reg.worst],
        "condition": reg.condition,
        "paired_by": paired_by,
        "max_fre_mm": args.max_fre_mm,
        "accepted": bool(accepted),
        "target_mm": None if target is None else target * 1000.0,
        "fle_mm": fle * 1000.0,
        "fle_source": "given" if args.fle is not None else "estimated",
        "tre_predicted_mm": None if tre is None else tre * 1000.0,
    }
    if args.json:
        emit_json(out)
    else:
        print(
            f"registration of {reg.n} fiducials (paired by {paired_by}): "
            f"FRE {out['fre_mm']:.3f} mm RMS"
            + ("" if accepted else f" — above {args.max_fre_mm:g} mm, accepted by --force")
        )
        for name, e in zip(reg.names, out["fre_per_fiducial_mm"]):
            print(f"  {name:>8}: {e:.3f} mm")
        if tre is not None:
            print(
                f"predicted TRE at target: {out['tre_predicted_mm']:.3f} mm "
                f"(FLE {out['fle_mm']:.3f} mm, {out['fle_source']})"
            )
        print("T_ct_patient [mm]:")
        for row in out["T_ct_patient"]:
            print("  " + " ".join(f"{v:10.4f}" for v in row))
    return 0
