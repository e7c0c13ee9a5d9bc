"""``dentnav register --ct FILE --patient FILE``: paired-point registration (F_reg, F_PLM1).

Both files hold the fiducials PLM1..PLMn in the same order, in mm: N×3 whitespace text
(optionally a name before x y z) or JSON (a list of [x, y, z], ``{"points": [...]}`` or
``{"PLM1": [x, y, z], ...}``).  ``--target x,y,z`` (mm, CT frame; e.g. the implant apex) asks
for Fitzpatrick's predicted TRE, from ``--fle`` (RMS fiducial localisation error, mm) or,
without it, from the FLE estimated from the FRE.

``--json`` keys: ``T_ct_patient`` (4×4, translation in mm), ``fre_mm`` (RMS),
``fre_per_fiducial_mm``, ``fiducials`` (names), ``worst_fiducial``, ``condition``
(σ1/σ2 of the CT fiducials), ``target_mm``, ``fle_mm``, ``fle_source`` (given / estimated),
``tre_predicted_mm`` (null without ``--target``).
"""

from __future__ import annotations

import argparse

from dentnav.cli._io import emit_json, parse_vector_mm
from navigation.calibration.registration import Registration, load_points
from planning import se3
from planning.errors import InputError


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ct", required=True, metavar="FILE", help="CT fiducials [mm]")
    parser.add_argument("--patient", required=True, metavar="FILE", help="digitized points [mm]")
    parser.add_argument("--target", metavar="X,Y,Z", help="target in CT [mm] for predicted TRE")
    parser.add_argument("--fle", type=float, metavar="MM", help="RMS fiducial localisation error")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    ct, names = load_points(args.ct)
    patient, _ = load_points(args.patient)
    reg = Registration.fit(ct, patient, names)
    if args.fle is not None and not args.fle >= 0:
        raise InputError(field="--fle", value=args.fle, expected="an RMS FLE ≥ 0 mm")
    fle = args.fle / 1000.0 if args.fle is not None else reg.estimated_fle()
    target = parse_vector_mm(args.target, "--target") if args.target else None
    tre = reg.predicted_tre(target, fle) if target is not None else None
    out = {
        "T_ct_patient": se3.to_mm(reg.T_ct_patient),
        "fre_mm": reg.fre * 1000.0,
        "fre_per_fiducial_mm": reg.fre_per_fiducial * 1000.0,
        "fiducials": list(reg.names),
        "worst_fiducial": reg.names[reg.worst],
        "condition": reg.condition,
        "target_mm": None if target is None else target * 1000.0,
        "fle_mm": fle * 1000.0,
        "fle_source": "given" if args.fle is not None else "estimated",
        "tre_predicted_mm": None if tre is None else tre * 1000.0,
    }
    if args.json:
        emit_json(out)
    else:
        print(f"registration of {reg.n} fiducials: FRE {out['fre_mm']:.3f} mm RMS")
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
