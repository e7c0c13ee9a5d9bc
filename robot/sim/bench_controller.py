"""Benchmark of one control tick: this controller vs pink (daqp, osqp), same problem.

A tick is *model update + QP build + solve* at a new configuration.  The benchmark first
records a realistic sequence of states by running the drill-axis controller in closed loop
on the kinematic model (approach from ~4 cm / ~12°, alignment, a feed at 2 mm/s toward the
depth stop), then replays the same states through

- ``dentnav`` — :class:`robot.controller.QPController` (one persistent OSQP, in-place
  updates, warm start), timed live in the loop;
- ``pink_daqp`` / ``pink_osqp`` — ``pink.solve_ik`` (pin-pink) with the daqp or osqp backend
  of qpsolvers, after ``Configuration.update(q)``.

Same tasks and limits for pink, in its vocabulary (its ``Δq = dq·dt``; gains ``α = gain·dt``;
the same weights as squared costs): pink cannot express a 2-DOF axis task or a lateral task
in the path frame, so the closest equivalent is one ``FrameTask`` on the tip whose target is
the path frame at the reference depth, re-oriented each tick by the smallest rotation that
takes the current drill axis onto the planned one (so the roll error is zero), with
position cost ``[√w_lat, √w_lat, √w_depth]`` and orientation cost ``[√w_ang, √w_ang, 0]``
in the tip frame; ``PostureTask``, damping, ``ConfigurationLimit`` (same gain 0.5),
``VelocityLimit``, ``AccelerationLimit`` (with braking) and the depth stop as a custom pink
``Limit`` (one row, the same clamp).

pin-pink and daqp are benchmark-only dependencies (``pip install dentnav[bench]``).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pinocchio as pin

from planning.errors import DeviceError, InputError
from planning.se3 import Array, frame_from_z, from_rotvec
from robot.controller import DrillQP, make_drill_qp
from robot.model import RobotModel
from robot.sim.layout import Q_READY

PLANNED_DEPTH = 0.010  # [m]


def record_states(n_ticks: int, seed: int = 0) -> tuple[RobotModel, DrillQP, list[dict]]:
    """Run the controller ``n_ticks`` on the kinematic model; return the recorded states
    (q, dq_prev, T_base_path, depth_ref, depth_rate) and the live tick times [s]."""
    rng = np.random.default_rng(seed)
    model = RobotModel()
    q = Q_READY + rng.uniform(-0.08, 0.08, size=model.nv)
    model.update(Q_READY)
    tilt = from_rotvec(rng.normal(scale=0.15, size=3))[:3, :3]
    entry = model.p_tip + np.array([0.0, 0.0, -0.01]) + rng.uniform(-0.005, 0.005, size=3)
    T_base_path = frame_from_z(tilt @ np.array([0.0, 0.0, -1.0]), entry)
    qp = make_drill_qp(model, PLANNED_DEPTH, Q_READY, T_base_path=T_base_path)
    dq = np.zeros(model.nv)
    states: list[dict] = []
    feed, d_ref = 0.002, -0.005
    for k in range(n_ticks):
        if k >= n_ticks // 3:  # feed toward (and into) the depth stop
            d_ref = min(PLANNED_DEPTH + 0.001, d_ref + feed * qp.controller.dt)
            rate = feed if d_ref < PLANNED_DEPTH + 0.001 else 0.0
        else:
            rate = 0.0
        qp.target.set(depth_ref=d_ref, depth_rate=rate)
        states.append(
            {
                "q": q.copy(),
                "dq_prev": dq.copy(),
                "depth_ref": d_ref,
                "depth_rate": rate,
            }
        )
        t0 = time.perf_counter()  # a tick: model update + build + solve
        model.update(q)
        res = qp.controller.solve(model, dq)
        states[-1]["tick_time"] = time.perf_counter() - t0
        states[-1]["dq"] = res.dq
        states[-1]["ok"] = res.ok
        dq = res.dq
        q = model.integrate(q, dq, qp.controller.dt)
    for s in states:
        s["T_base_path"] = T_base_path
    return model, qp, states


class _PinkProblem:
    """The same drill QP in pink's vocabulary (see the module docstring)."""

    def __init__(self, model: RobotModel, qp: DrillQP) -> None:
        try:
            import pink
            from pink.limits import AccelerationLimit, ConfigurationLimit, Limit, VelocityLimit
            from pink.tasks import FrameTask, PostureTask
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise DeviceError(
                f"pin-pink is needed for the comparison ({exc}); pip install 'dentnav[bench]'"
            ) from None
        self.pink = pink
        self.model = model
        ctrl = qp.controller
        self.dt = dt = ctrl.dt
        tasks = {t.name: t for t in ctrl.tasks}
        lat, ang, dep = tasks["lateral"], tasks["axis_alignment"], tasks["depth"]
        post, damp = tasks["posture"], tasks["damping"]
        self.frame = model.tip_frame
        self.fid = model.frame_id(self.frame)
        self.frame_task = FrameTask(
            self.frame,
            position_cost=[
                math.sqrt(lat.weight[0]),
                math.sqrt(lat.weight[1]),
                math.sqrt(dep.weight[0]),
            ],
            orientation_cost=[math.sqrt(ang.weight[0]), math.sqrt(ang.weight[1]), 0.0],
            gain=min(1.0, lat.gain * dt),
        )
        self.posture_task = PostureTask(cost=math.sqrt(post.weight[0]), gain=post.gain * dt)
        self.posture_task.set_target(post.q_ref.copy())
        self.damping = float(damp.weight[0])
        target, stop = qp.target, qp.depth_stop
        pmodel = model.model

        class DepthStop(Limit):
            """``z_pathᵀ J_lin Δq ≤ dt · max(γ (d_max − d)/dt, −v_back)``."""

            def compute_qp_inequalities(self, configuration, dt):
                J = pin.getFrameJacobian(
                    pmodel, configuration.data, self_fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
                )
                p = configuration.data.oMf[self_fid].translation
                d = float(target.z @ (p - target.origin))
                h = max(stop.gain * (stop.max_depth - d) / dt, -stop.max_backoff)
                return (target.z @ J[:3])[None, :], np.array([h * dt])

        self_fid = self.fid
        self.accel_limit = AccelerationLimit(pmodel, model.a_max.copy())
        self.limits = [
            ConfigurationLimit(pmodel, config_limit_gain=0.5),
            VelocityLimit(pmodel),
            self.accel_limit,
            DepthStop(),
        ]
        self.target = target
        self.configuration = pink.Configuration(pmodel, pmodel.createData(), model.q.copy())

    def tick(self, state: dict, solver: str) -> Array:
        """One pink tick at a recorded state: update, retarget, solve_ik; returns dq [rad/s]."""
        conf = self.configuration
        conf.update(state["q"])
        self.target.set(state["T_base_path"], depth_ref=state["depth_ref"], validate=False)
        # target: path frame at the reference depth, with the current roll of the drill
        oMt = conf.data.oMf[self.fid]
        z_t, z_p = oMt.rotation[:, 2], self.target.z
        axis = np.cross(z_t, z_p)
        s, c = np.linalg.norm(axis), float(z_t @ z_p)
        rot = from_rotvec(axis / s * math.atan2(s, c))[:3, :3] if s > 1e-12 else np.eye(3)
        p_ref = self.target.origin + state["depth_ref"] * z_p
        self.frame_task.set_target(pin.SE3(rot @ oMt.rotation, p_ref))
        self.accel_limit.set_last_integration(state["dq_prev"], self.dt)
        return self.pink.solve_ik(
            conf,
            [self.frame_task, self.posture_task],
            self.dt,
            solver=solver,
            damping=self.damping,
            limits=self.limits,
            safety_break=False,
        )


def _ufunc_cost(n: int = 20000) -> float:
    """Median cost [µs] of one 7-element ``np.subtract(..., out=...)`` in this run: the
    controller is bound by per-call overhead, so this calibrates the machine's load."""
    a, b = np.zeros(7), np.ones(7)
    runs = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            np.subtract(a, b, out=a)
        runs.append((time.perf_counter() - t0) / n * 1e6)
    return float(np.median(runs))


def _stats(times_s: list[float]) -> tuple[float, float]:
    a = np.asarray(times_s) * 1e6
    return float(np.median(a)), float(np.percentile(a, 95))


def run_benchmark(n_ticks: int = 1500, seed: int = 0, pink_ticks: int | None = None) -> dict:
    """Median / p95 tick times [µs] and ratios; see the module docstring."""
    if n_ticks < 50:
        raise InputError(field="ticks", value=n_ticks, expected="≥ 50")
    model, qp, states = record_states(n_ticks, seed)
    warm = min(50, n_ticks // 10)
    ours = [s["tick_time"] for s in states[warm:]]
    ok = sum(bool(s["ok"]) for s in states)
    med, p95 = _stats(ours)
    out: dict[str, Any] = {
        "ticks": n_ticks,
        "tick_us_median": med,
        "tick_us_p95": p95,
        "solver_ok_fraction": ok / n_ticks,
    }
    pink_problem = _PinkProblem(model, qp)
    idx = np.arange(warm, n_ticks)
    if pink_ticks is not None and pink_ticks < idx.size:
        idx = np.linspace(warm, n_ticks - 1, pink_ticks).astype(int)
    for solver in ("daqp", "osqp"):
        times, diffs = [], []
        for i in idx:
            s = states[i]
            t0 = time.perf_counter()
            dq = pink_problem.tick(s, solver)
            times.append(time.perf_counter() - t0)
            diffs.append(float(np.max(np.abs(dq - s["dq"]))))
        m, p = _stats(times)
        out[f"pink_{solver}_us_median"] = m
        out[f"pink_{solver}_us_p95"] = p
        out[f"pink_{solver}_ratio"] = m / med
        out[f"pink_{solver}_dq_diff_median"] = float(np.median(diffs))
    out["numpy_ufunc_us"] = _ufunc_cost()
    out["target_us"] = 50.0
    out["target_ratio_vs_pink_daqp"] = 2.4
    out["meets_targets"] = bool(med <= 50.0 and out["pink_daqp_ratio"] >= 2.4)
    return out
