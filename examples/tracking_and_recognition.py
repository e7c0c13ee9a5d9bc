"""Track the paper's three markers (T, L, Seven) on simulated stereo IR images.

What it shows, headless, in a few seconds:

1. the simulated operating field (:class:`navigation.sim.world.SimWorld`): the Bumblebee2
   stereo camera 0.55 m from the jaw phantom, the patient marker (L) on the stent, the
   handpiece (T) above the planned entry and the digitizer (Seven) on fiducial PLM2;
2. every frame is rendered as two 640×480 8-bit images (LED spots, sensor noise, stray
   reflections) and goes through the real tracker (paper Fig. 7–8: threshold, morphology,
   centroids, epipolar matching, triangulation, geometric identification, SVD pose);
3. one LED of the handpiece is hidden for a while (a finger over it): the marker is still
   identified from four LEDs (status ``partial``); the digitizer turned away from the camera
   (its LEDs outside their emission cone) is ``missing`` — never a stale pose;
4. each pose is compared with the simulation's ground truth.

Run:  python examples/tracking_and_recognition.py [--frames 48] [--stray 3] [--seed 0]
Prints JSON: per marker, the count of each status, the mean LED-fit RMS [mm] and the pose
error against the truth (position [mm], rotation [°]); and the tracker's time per frame.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from navigation.sim.world import SimWorld
from planning import se3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=48, help="frames to track (48 = 1 s)")
    ap.add_argument("--stray", type=int, default=3, help="stray reflections per image")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    world = SimWorld.default(seed=args.seed)
    tracker = world.tracker()
    T_cam_tip = world.T_cam_jaw0 @ world.T_ct_tip_working(-0.005)  # 5 mm above the entry
    plm2 = world.phantom.plan.fiducials["PLM2"]
    stats: dict[str, dict[str, list]] = {}
    t_track = 0.0
    for k in range(args.frames):
        t = k / 48.0
        truth = {
            "tool": world.T_cam_tool(T_cam_tip),
            "digitizer": world.digitizer_pose_at(plm2, t),
        }
        phase = k / max(args.frames - 1, 1)
        occluded = {"tool": [0]} if 0.25 <= phase < 0.5 else None  # a finger on LED 0
        if phase >= 0.75:  # the digitizer put down, facing away from the camera
            T = truth["digitizer"]
            truth["digitizer"] = se3.make_transform(
                se3.from_rotvec(np.array([math.pi * 0.8, 0.0, 0.0]))[:3, :3] @ T[:3, :3],
                T[:3, 3],
            )
        frame = world.render(t, truth, stray=args.stray, occluded=occluded)
        t0 = time.perf_counter()
        res = tracker.process(frame)
        t_track += time.perf_counter() - t0
        truth["patient"] = world.T_cam_patient(t)
        for role, T_true in truth.items():
            mp = res.markers[world.marker_name(role)]
            s = stats.setdefault(role, {"status": [], "rms": [], "dp": [], "dr": []})
            s["status"].append(mp.status.value)
            if mp.has_pose:
                s["rms"].append(mp.rms)
                s["dp"].append(np.linalg.norm(mp.T_cam_marker[:3, 3] - T_true[:3, 3]))
                s["dr"].append(se3.rotation_distance(mp.T_cam_marker, T_true))
    report = {}
    for role, s in stats.items():
        counts = {v: s["status"].count(v) for v in sorted(set(s["status"]))}
        report[role] = {
            "marker": world.marker_name(role),
            "statuses": counts,
            "led_fit_rms_mm": float(np.mean(s["rms"]) * 1e3) if s["rms"] else None,
            "position_error_mm_mean": float(np.mean(s["dp"]) * 1e3) if s["dp"] else None,
            "rotation_error_deg_mean": float(np.degrees(np.mean(s["dr"]))) if s["dr"] else None,
        }
    report["tracker_ms_per_frame"] = round(t_track / args.frames * 1e3, 2)
    print(json.dumps(report, indent=2))
    # the hidden LED gives partial poses, the turned-away digitizer is missing, never stale
    assert report["tool"]["statuses"].get("partial", 0) > 0
    assert report["digitizer"]["statuses"].get("missing", 0) > 0
    assert report["patient"]["statuses"].get("ok", 0) >= 0.9 * args.frames


if __name__ == "__main__":
    main()
