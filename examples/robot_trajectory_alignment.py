"""Align the robot-held drill with a planned implant axis in PyBullet (ground-truth poses).

What it shows, headless, in a few seconds:

1. the shipped 7-DOF arm (Panda kinematic parameters) with a contra-angle handpiece, and the
   jaw phantom 0.55 m in front of it, loaded in PyBullet (``p.DIRECT``, a joint velocity
   interface over PyBullet's joint servos, gravity, 1 kHz);
2. a planned axis on the bone block (entry 4 mm off the crest centre, 10° buccal tilt);
3. every 1 ms tick (:class:`robot.loop.DrillLoop`): the planned axis in the robot base frame
   (here from the TRUE jaw pose, :class:`robot.loop.GroundTruthAxis` — the closed-loop round
   replaces it by the tracked chain, paper eq. 1, mapped into ``base`` by the hand-eye
   calibration), one Pinocchio pass, the safety supervisor (approach → align → drill), one
   OSQP solve (lateral + axis + depth tasks, posture, damping; joint position / velocity /
   acceleration limits; depth stop), the velocity command to PyBullet;
4. the jaw breathing (0.3 mm, 4 s period) and drifting (0.1 mm/s) while the drill aligns on
   the moving axis; it stops when drilling would start (``--drill`` goes on: feed at 2 mm/s
   to the depth stop, dwell, retract).

Run:  python examples/robot_trajectory_alignment.py [--static] [--seconds 3] [--drill]
Prints a JSON summary: the supervisor's transitions, the last observation in each state
(mm, degrees), the TRUE final errors from PyBullet's link frames, the controller's median tick time (QP
build + solve) and the real-time factor of the whole simulation.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from navigation.sim.patient_motion import Breathing, CompositeMotion, Drift, StaticJaw
from planning.se3 import angle_between, frame_from_z, from_rotvec
from robot.controller import make_drill_qp
from robot.loop import DrillLoop, LinearFeed
from robot.model import RobotModel
from robot.sim.ground_truth_axis import GroundTruthAxis
from robot.sim.world import PyBulletBackend, World
from robot.supervisor import State, Supervisor, SupervisorConfig

PLANNED_DEPTH = 0.010  # [m]
STANDOFF = 0.005  # pre-entry point above the entry along the axis [m]


def planned_axis_in_jaw() -> np.ndarray:
    """T_jaw_path: entry on the bone crest, z into the bone, tilted 10° about the arch (x)."""
    z = from_rotvec((math.radians(10.0), 0.0, 0.0))[:3, :3] @ np.array([0.0, 0.0, -1.0])
    return frame_from_z(z, origin=(0.004, 0.0, 0.0))


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--static", action="store_true", help="no patient motion")
    ap.add_argument("--seconds", type=float, default=3.0, help="simulated time [s]")
    ap.add_argument(
        "--drill", action="store_true", help="go on: drill, dwell, retract (feed 2 mm/s)"
    )
    args = ap.parse_args(argv)

    motion = StaticJaw() if args.static else CompositeMotion(Drift(), Breathing())
    world = World(jaw_motion=motion)  # joint servos behind a velocity interface, gravity on
    model = RobotModel()
    # start away from the plan: 5 joints off the ready pose (~4 cm, ~12° from the axis)
    world.reset_joints(world.layout.q_ready + np.array([0.08, -0.06, 0.0, 0.05, 0.1, -0.08, 0.0]))
    qp = make_drill_qp(model, PLANNED_DEPTH, q_ref=world.layout.q_ready)
    sup = Supervisor(SupervisorConfig(planned_depth=PLANNED_DEPTH, standoff=STANDOFF))
    T_jaw_path = planned_axis_in_jaw()
    loop = DrillLoop(
        PyBulletBackend(world), model, qp, sup, GroundTruthAxis(world, T_jaw_path), LinearFeed(2e-3)
    )

    wall0 = time.perf_counter()
    sup.start(0.0)
    logs, last = [], {}
    seconds = max(args.seconds, 16.0) if args.drill else args.seconds
    for _ in range(round(seconds / world.dt)):
        lg = loop.tick()
        logs.append(lg)
        last[lg.state.value] = {
            "t": round(lg.t, 4),
            "lateral_mm": round(lg.lateral * 1e3, 4),
            "angle_deg": round(math.degrees(lg.angle), 4),
            "depth_mm": round(lg.depth * 1e3, 4),
        }
        if sup.state is State.DONE or (sup.state is State.DRILL and not args.drill):
            break
    wall = time.perf_counter() - wall0
    # true residuals at the end, from PyBullet's own link frame (not the Pinocchio model)
    T_true_tip = world.link_pose("tip")
    T_true_path = world.T_base_jaw @ T_jaw_path
    p_path = np.linalg.solve(T_true_path, np.append(T_true_tip[:3, 3], 1.0))[:3]
    solved = [lg.tick_time * 1e6 for lg in logs if lg.tick_time > 0]
    summary = {
        "final_state": sup.state.value,
        "transitions": [
            {"t": round(tr.t, 4), "to": tr.to_state.value, "cause": tr.cause}
            for tr in sup.transitions
        ],
        "last_observation_per_state": last,
        "true_final_lateral_mm": float(np.hypot(*p_path[:2]) * 1e3),
        "true_final_depth_mm": float(p_path[2] * 1e3),
        "true_final_angle_deg": math.degrees(angle_between(T_true_tip[:3, 2], T_true_path[:3, 2])),
        "controller_tick_us_median": float(np.median(solved)),
        "simulated_s": logs[-1].t + world.dt,
        "realtime_factor": (logs[-1].t + world.dt) / wall,
    }
    world.close()
    print(json.dumps(summary, indent=2))
    return summary


if __name__ == "__main__":
    main()
