"""Robot-held drilling of one planned implant with the optical tracker in the loop (PyBullet).

What it does, headless, nothing taken from the simulation's ground truth in the loop:

1. builds the scene: the 7-DOF arm with the handpiece (tool marker ``T``), the jaw phantom
   (patient marker ``L`` on the stent) carrying the synthetic CT phantom and its site-36 plan,
   the fixed stereo camera (Bumblebee2 model, 0.1 px centroid noise), the patient drifting and
   breathing (:meth:`PatientMotion.typical`);
2. hand-eye calibration: scripted arm poses seen by the camera, tracked on rendered images →
   ``T_base_cam`` and ``T_flange_tool`` (OpenCV Park–Martin + refinement);
3. registration: the robot-held tip on the stent's fiducials, expressed in the tracked patient
   frame (paper eq. 2) → ``T_ct_patient``;
4. the 1 kHz loop: camera frames at 60 Hz with 20 ms latency through the real tracker, the
   tracked chain (paper eq. 1) → the planned axis in the robot base, the safety supervisor,
   the OSQP task controller; ruckig approach (re-targeted on the moving jaw), align, ruckig
   feed to the depth stop, dwell, retract;
5. the hole measured from the TRUE tip path in the jaw's CT frame (entry, apex, angle, depth;
   :mod:`planning.outcome`) with its error budget.

Run:  python examples/robot_held_drilling.py [--seed 1] [--jerk 2.5] [--quick]
``--jerk T``: a 0.8 mm patient jerk T seconds into the loop; ``--quick``: a 4 mm hole at 6 mm/s
(≈ 10 s of wall time instead of ≈ 30 s on a busy 2-core machine).  Prints a JSON summary (mm,
degrees): the deviations, the budget, the calibration figures, the supervisor's transitions,
the real-time factor of the loop and the controller's median tick.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from navigation.sim.jaw_motion import Jerk
from navigation.sim.patient_motion import PatientMotion
from planning.plan import Implant
from planning.trajectory import FeedLimits
from robot.sim.campaign import MOTION_CENTER
from robot.sim.closed_loop import ClosedLoopTrial, TrialConfig, trial_phantom


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=1, help="noise / motion seed (1)")
    ap.add_argument("--jerk", type=float, default=None, metavar="T", help="jerk at T s")
    ap.add_argument("--still", action="store_true", help="no patient motion")
    ap.add_argument("--quick", action="store_true", help="shallow hole, fast feed")
    args = ap.parse_args(argv)

    motion = None if args.still else PatientMotion.typical(args.seed, center=MOTION_CENTER)
    options: dict = {}
    if args.quick:
        imp = trial_phantom(6).plan.implant()
        options = dict(
            implant=Implant.from_axis(imp.site, imp.entry, imp.axis, imp.length, imp.diameter,
                                      4e-3),
            feed=FeedLimits(feed_rate=6e-3, feed_acceleration=60e-3, feed_jerk=600e-3,
                            retract_rate=20e-3, retract_acceleration=200e-3,
                            retract_jerk=2000e-3),
            handeye_frames=4, registration_frames=20,
        )  # fmt: skip
    jerk = None
    if args.jerk is not None:
        jerk = Jerk(args.jerk, (0.0, 0.6e-3, 0.5e-3), duration=0.15)
    cfg = TrialConfig(seed=args.seed, motion=motion, jerk=jerk, **options)
    res = ClosedLoopTrial(cfg).run()
    d = res.to_dict()
    summary = {
        "completed": res.completed,
        "final_state": res.final_state,
        "deviation": d["deviation"],
        "budget_mm_deg": res.budget,
        "handeye": res.handeye,
        "registration": res.registration,
        "transitions": d["transitions"],
        "retries": res.retries,
        "camera_frames": res.frames,
        "simulated_s": res.sim_time,
        "realtime_factor": res.realtime_factor,
        "controller_tick_us_median": res.tick_us_median,
    }
    print(json.dumps(summary, indent=2, default=float))
    if res.deviation is None or not math.isfinite(res.deviation.entry):
        sys.exit(1)
    return summary


if __name__ == "__main__":
    main()
