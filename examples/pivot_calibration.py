"""Tool-tip (pivot) calibration of the handpiece and the digitizer (paper III.B.2.a, eq. 3)
through the simulated camera and the tracker.

What it shows, headless, in a few seconds:

1. each instrument's tip rests in a divot beside the jaw while a hand pivots it: a cone sweep
   of ~32° about its working direction with a little roll and tremor
   (:class:`navigation.sim.motions.PivotMotion`), the LEDs kept inside their emission cone;
2. every frame is rendered (0.1 px centroid noise, stray reflections) and tracked; the ok
   poses feed the three solvers of :mod:`navigation.calibration.pivot` — the algebraic least squares of
   eq. 3, the sphere fit and the robust (RANSAC) one;
3. a second handpiece session in which the tip slips 3 mm out of the divot for a moment:
   the robust solver rejects those poses, the plain least squares is pulled off;
4. the drill axis of the handpiece (a pivot fixes only the tip position) from spinning the
   bit in a sleeve (:func:`navigation.procedure.calibration.fit_spin_axis`).

Run:  python examples/pivot_calibration.py [--seconds 2.5] [--seed 0]
Prints JSON: per instrument and solver the tip [mm], RMS [mm], spread [°], verdict and the
TRUE tip error [mm]; the slip session; the axis error [°].
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from navigation.calibration.pivot import calibrate_pivot
from navigation.markers.pose import MarkerStatus
from navigation.procedure.calibration import fit_spin_axis
from navigation.sim.motions import PivotMotion, SleeveSpin, Tremor, placement_score
from navigation.sim.world import DIVOT_OFFSET_CAM, SimWorld
from planning import se3


def neutral_pose(world: SimWorld, role: str) -> np.ndarray:
    """The marker pose with the tip in the divot and the instrument in its working
    orientation (the one in which its marker faces the camera)."""
    divot = se3.apply(world.T_cam_jaw0, world.implant.entry) + DIVOT_OFFSET_CAM
    R = world.T_cam_jaw0[:3, :3] @ world.T_ct_tip_working()[:3, :3]
    T_cam_tip = se3.make_transform(R, divot)
    return world.T_cam_tool(T_cam_tip) if role == "tool" else world.T_cam_digitizer(T_cam_tip)


def track(world: SimWorld, tracker, role: str, poses_fn, n: int, t0: float) -> np.ndarray:
    out = []
    for k in range(n):
        t = t0 + k / 48.0
        res = tracker.process(world.render(t, {role: poses_fn(k / 48.0)}, stray=2))
        mp = res.markers[world.marker_name(role)]
        if mp.status is MarkerStatus.OK:
            out.append(mp.T_cam_marker)
    return np.stack(out)


def solve_all(poses: np.ndarray, b_true: np.ndarray) -> dict:
    out = {}
    for method in ("algebraic", "sphere", "robust"):
        r = calibrate_pivot(poses, method)
        out[method] = {
            "tip_mm": [round(float(x) * 1e3, 3) for x in r.tip_offset],
            "rms_mm": round(r.rms * 1e3, 3),
            "spread_deg": round(math.degrees(r.rotation_spread), 1),
            "inliers": f"{r.n_inliers}/{r.n_poses}",
            "verdict": r.verdict.value,
            "tip_error_mm": round(float(np.linalg.norm(r.tip_offset - b_true)) * 1e3, 3),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.5, help="pivoting time per session")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    world = SimWorld.default(seed=args.seed)
    tracker = world.tracker()
    n = round(args.seconds * 48)
    report: dict = {"frames_per_session": n}
    t = 0.0
    for role, T_marker_tip in (("digitizer", world.T_digitizer_dtip), ("tool", world.T_tool_tip)):
        b = T_marker_tip[:3, 3]
        T0 = neutral_pose(world, role)
        motion = PivotMotion(args.seconds, math.radians(32.0), tremor=Tremor(3e-5, seed=args.seed))
        score = placement_score(
            world.rig, world.markers[role], np.stack([motion.pose(T0, b, s) for s in
                                                       np.linspace(0, args.seconds, 24)]),
        )  # fmt: skip
        poses = track(world, tracker, role, lambda s, m=motion, T0=T0, b=b: m.pose(T0, b, s), n, t)
        t += args.seconds
        report[role] = {
            "marker": world.marker_name(role),
            "ok_poses": len(poses),
            "in_view_margin_px": round(score, 1),
            **solve_all(poses, b),
        }
    # the handpiece again, its tip slipping 3 mm out of the divot for 15 % of the time
    b = world.T_tool_tip[:3, 3]
    T0 = neutral_pose(world, "tool")
    slip = PivotMotion(args.seconds, math.radians(32.0), slip=3e-3)
    poses = track(world, tracker, "tool", lambda s: slip.pose(T0, b, s), n, t)
    t += args.seconds
    report["tool_with_slip"] = solve_all(poses, b)
    # the drill axis: spin the bit in a sleeve
    axis_cam = T0[:3, :3] @ world.T_tool_tip[:3, 2]
    spin = SleeveSpin(1.25, math.radians(40.0), seed=args.seed)
    poses = track(world, tracker, "tool", lambda s: spin.pose(T0, b, axis_cam, s), 60, t)
    tip = np.asarray(report["tool"]["robust"]["tip_mm"]) * 1e-3  # the calibrated tip
    fit = fit_spin_axis(poses, tip)
    report["drill_axis"] = {
        "axis_rms_deg": round(math.degrees(fit.rms), 3),
        "spin_range_deg": round(math.degrees(fit.range), 1),
        "axis_error_deg": round(
            math.degrees(se3.angle_between(fit.axis, world.T_tool_tip[:3, 2])), 3
        ),
    }
    print(json.dumps(report, indent=2))
    assert report["tool"]["robust"]["tip_error_mm"] < 0.5
    assert report["digitizer"]["robust"]["tip_error_mm"] < 0.5
    slipped = report["tool_with_slip"]
    assert slipped["robust"]["tip_error_mm"] < slipped["algebraic"]["tip_error_mm"]


if __name__ == "__main__":
    main()
