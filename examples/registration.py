"""Digitize the stent fiducials with the tracked digitizer and register the CT plan to the
patient marker (paper eq. 2, F_reg with F_PLM1), with FRE and TRE.

What it shows, headless, in a few seconds:

1. the digitizer tip rests on each stent bead PLM1..3 (a seeded placement error of
   ~0.15 mm) while the jaw breathes and drifts; each frame's tip is expressed in the patient
   marker frame (eq. 2, :class:`navigation.calibration.digitize.Digitizer`) and averaged over a one-second
   still window — per frame the points scatter by millimetres (the L marker's 20 mm short
   arm makes its rotation the noisiest part), the mean is what counts;
2. paired-point registration of the CT fiducials to the digitized points
   (:class:`navigation.calibration.registration.Registration`, SVD with the reflection guard): the FRE,
   Fitzpatrick's predicted TRE at the implant entry and apex, and the TRUE TRE from the
   simulation's ground truth;
3. a careless digitization — PLM2 taken 2.5 mm off its bead: the FRE limit refuses it,
   names the worst fiducial, and re-digitizing that one restores the registration.

Run:  python examples/registration.py [--window 48] [--seed 0]
Prints JSON (mm): the digitized points' jitter, FRE per fiducial, predicted and true TRE,
and the refused-then-repaired registration.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from navigation.calibration.digitize import Digitizer
from navigation.calibration.registration import Registration
from navigation.markers.pose import MarkerStatus
from navigation.sim.patient_motion import PatientMotion
from navigation.sim.world import SimWorld
from planning import se3
from planning.errors import DigitizationError, RegistrationError


def digitize(world: SimWorld, tracker, point_ct, window: int, t0: float, rng) -> tuple:
    """One fiducial: the digitizer held on ``point_ct`` [m] until a window is accepted."""
    dig = Digitizer(
        world.T_digitizer_dtip[:3, 3], window=window, max_motion=10e-3,
        accepted=(MarkerStatus.OK, MarkerStatus.PARTIAL),
    )  # fmt: skip
    pen = int(rng.integers(2**31))  # one hand-held pen tilt per fiducial
    t = t0
    while True:
        T = world.digitizer_pose_at(point_ct, t, np.random.default_rng(pen))
        res = tracker.process(world.render(t, {"digitizer": T}, stray=2))
        t += 1.0 / 48.0
        dig.add(
            res.markers[world.marker_name("patient")], res.markers[world.marker_name("digitizer")]
        )
        if dig.ready:
            try:
                return dig.result(), t
            except DigitizationError:  # a non-ok frame in the window: keep holding
                continue


def true_tre(reg: Registration, world: SimWorld, p_ct) -> float:
    return float(
        np.linalg.norm(se3.apply(reg.T_ct_patient @ se3.invert(world.T_ct_patient), p_ct) - p_ct)
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--window", type=int, default=48, help="frames averaged per fiducial")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    world = SimWorld.default(seed=args.seed, motion=PatientMotion.typical(args.seed))
    tracker = world.tracker()
    rng = np.random.default_rng(args.seed)
    plan, imp = world.phantom.plan, world.implant
    names = plan.fiducial_names
    points, jitter, t = [], {}, 0.0
    for name in names:
        placed = plan.fiducials[name] + rng.normal(0.0, 0.15e-3 / math.sqrt(3), 3)
        p, t = digitize(world, tracker, placed, args.window, t, rng)
        points.append(p.point)
        jitter[name] = {"jitter_rms_mm": round(p.jitter_rms * 1e3, 2), "frames": p.n_frames}
    reg = Registration.fit(plan.fiducial_points(), np.stack(points), names, max_fre=1e-3)
    fle = reg.estimated_fle()
    report = {
        "digitized": jitter,
        "fre_mm": round(reg.fre * 1e3, 3),
        "fre_per_fiducial_mm": {n: round(v * 1e3, 3) for n, v in zip(names, reg.fre_per_fiducial)},
        "predicted_tre_mm": {
            "entry": round(reg.predicted_tre(imp.entry, fle) * 1e3, 3),
            "apex": round(reg.predicted_tre(imp.apex, fle) * 1e3, 3),
        },
        "true_tre_mm": {
            "entry": round(true_tre(reg, world, imp.entry) * 1e3, 3),
            "apex": round(true_tre(reg, world, imp.apex) * 1e3, 3),
        },
        "rotation_error_deg": round(
            math.degrees(se3.rotation_distance(reg.T_ct_patient, world.T_ct_patient)), 3
        ),
    }
    # PLM2 digitized 2.5 mm off its bead: refused, the worst fiducial named, then redone
    bad = list(points)
    off, t = digitize(
        world, tracker, plan.fiducials["PLM2"] + np.array([2.5e-3, 0, 0]), args.window, t, rng
    )
    bad[1] = off.point
    try:
        Registration.fit(plan.fiducial_points(), np.stack(bad), names, max_fre=0.5e-3)
        refused = None
    except RegistrationError as exc:
        refused = str(exc)
    loose = Registration.fit(plan.fiducial_points(), np.stack(bad), names)
    fixed = loose.replace(loose.worst, points[loose.worst])
    report["careless_plm2"] = {
        "refused": refused,
        "fre_mm": round(loose.fre * 1e3, 3),
        "worst": names[loose.worst],
        "true_tre_entry_mm": round(true_tre(loose, world, imp.entry) * 1e3, 3),
        "after_redigitizing_fre_mm": round(fixed.fre * 1e3, 3),
    }
    print(json.dumps(report, indent=2))
    assert report["true_tre_mm"]["entry"] < 1.5 and refused is not None
    assert report["careless_plm2"]["fre_mm"] > report["fre_mm"]


if __name__ == "__main__":
    main()
