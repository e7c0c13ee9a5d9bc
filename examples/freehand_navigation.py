"""Freehand navigated drilling, simulated end to end (paper IV, "path tracking").

What it shows, headless, in about ten seconds:

1. the simulated operating field (:class:`navigation.sim.world.SimWorld`): the jaw phantom
   with its site-36 plan 0.55 m in front of the simulated Bumblebee2, the patient marker on
   the stent, the jaw drifting and breathing (:class:`navigation.sim.patient_motion.PatientMotion`);
2. the chain's fixed values *estimated* on tracked rendered frames
   (:func:`navigation.sim.calibration.calibrate`): pivot calibrations of the handpiece and
   the digitizer, PLM1..3 digitized and registered (FRE, the true error at the entry);
3. a simulated surgeon (:class:`navigation.sim.hand.SimulatedHand`: 150–250 ms reaction delay,
   1–2 Hz bandwidth, 8–12 Hz tremor, drift) who sees only the guidance computed from the
   tracked images through the calibrated chain (eq. 1), approaching, aligning and drilling
   to depth (:func:`navigation.sim.freehand.run_session`);
4. the drilled hole measured from the TRUE tip path against the plan
   (:func:`planning.outcome.measure_hole`): entry, apex, angle and depth deviations — the
   same measure as robot mode's campaign.

Run:  python examples/freehand_navigation.py [--seed 0] [--still] [--occlude]
Prints JSON: the deviations [mm, °], the depth-stop verdict, the phases' start times, the
frames tracked / lost, the calibration figures and the mean displayed-tip error.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from navigation.sim.freehand import FreehandConfig, Occlusion, run_session
from navigation.sim.patient_motion import PatientMotion
from navigation.sim.world import SimWorld


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="seeds world, surgeon, noise")
    parser.add_argument("--still", action="store_true", help="no patient motion")
    parser.add_argument(
        "--occlude", action="store_true", help="hide the handpiece for 1 s at t = 8 s"
    )
    args = parser.parse_args()

    t0 = time.perf_counter()
    motion = PatientMotion.still() if args.still else PatientMotion.typical(args.seed)
    world = SimWorld.default(seed=args.seed, motion=motion)
    occlusions = (Occlusion(8.0, 9.0, "tool"),) if args.occlude else ()
    result = run_session(world, FreehandConfig(occlusions=occlusions), seed=args.seed)

    d = result.deviation
    err = result.tracking_error()
    report = {
        "deviation": None if d is None else {
            "entry_mm": round(d.entry * 1e3, 3),
            "apex_mm": round(d.apex * 1e3, 3),
            "angle_deg": round(math.degrees(d.angle), 3),
            "depth_mm": round(d.depth * 1e3, 3),
            "lateral_entry_mm": round(d.lateral_entry * 1e3, 3),
            "depth_stop_violation": d.depth_stop_violation,
        },
        "completed": result.completed,
        "phases_s": {phase: round(t, 2) for t, phase in result.phases},
        "frames": result.frames,
        "frames_tracked": result.frames_tracked,
        "frames_lost": result.frames_lost,
        "displayed_tip_error_mm_mean": round(float(np.mean(err)) * 1e3, 3) if len(err) else None,
        "calibration": {k: round(v, 3) if isinstance(v, float) else v
                        for k, v in result.calibration.to_dict().items()},
        "surgeon": {
            "reaction_delay_s": round(result.hand.reaction_delay, 3),
            "bandwidth_hz": round(result.hand.bandwidth_hz, 2),
            "tremor_rms_mm": round(result.hand.tremor_rms * 1e3, 3),
        },
        "simulated_s": round(result.duration, 2),
        "wall_s": round(time.perf_counter() - t0, 2),
    }  # fmt: skip
    print(json.dumps(report, indent=2))
    return 0 if d is not None else 1


if __name__ == "__main__":
    raise SystemExit(main())
