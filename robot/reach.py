"""Reachability of a planned axis, checked before any motion.

:func:`check_reachable` runs the drill-axis QP offline on the kinematic model (no robot, no
simulation): from a start configuration it drives the tip to the pre-entry point
(``standoff`` above the entry) and then to the planned depth, with the same tasks and limits
as in the loop.  The plan is refused with a :class:`~planning.errors.ReachabilityError` naming
the pose and the reason when

- the tip does not converge onto the axis (lateral > ``tol_lateral``, angle > ``tol_angle``,
  depth off by > ``tol_depth``) — outside the reachable workspace, or blocked by joint limits;
- a joint ends within ``min_joint_margin`` [rad] of a limit;
- the tip Jacobian's smallest singular value falls below ``min_sigma`` (near a singularity:
  outside the dexterous workspace, the arm could not correct patient motion).

The check runs on its own :meth:`~robot.model.RobotModel.fork` of the model (it owns that
state and updates it once per simulated tick); the caller's model is never written, and
:func:`solve_ik` computes on a private Pinocchio data.

Units: m, rad.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from planning.errors import ReachabilityError
from planning.se3 import Array, validate_transform
from robot.controller import make_drill_qp
from robot.model import RobotModel


class ReachResult(NamedTuple):
    """Configurations at the pre-entry point and at the planned depth [rad], the smallest
    joint margin [rad] and the smallest singular value of the tip Jacobian along the way."""

    q_pre_entry: Array
    q_final: Array
    min_joint_margin: float
    min_sigma: float


def _pose_text(T: Array) -> str:
    p = T[:3, 3] * 1e3
    z = T[:3, 2]
    return (
        f"entry ({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) mm, axis ({z[0]:.3f}, {z[1]:.3f}, {z[2]:.3f})"
    )


def check_reachable(
    model: RobotModel,
    T_base_path: Array,
    planned_depth: float,
    q_start: Array,
    *,
    standoff: float = 5e-3,
    q_ref: Array | None = None,
    max_ticks: int = 4000,
    dt: float = 1e-3,
    tol_lateral: float = 1e-5,
    tol_angle: float = math.radians(0.01),
    tol_depth: float = 1e-5,
    min_joint_margin: float = 0.05,
    min_sigma: float = 0.05,
) -> ReachResult:
    """See the module docstring.  ``model`` is only read (the check runs on a fork)."""
    T = validate_transform(T_base_path, "T_base_path")
    q = model.check_configuration(q_start, "q_start").copy()
    model = model.fork()  # this check's own per-tick state
    model.update(q)
    qp = make_drill_qp(model, planned_depth, q if q_ref is None else q_ref, T_base_path=T, dt=dt)
    ctrl, target = qp.controller, qp.target
    stop_depth = qp.depth_stop.max_depth
    margin, sigma_min = math.inf, math.inf
    out = []
    for goal in (-standoff, stop_depth):
        target.set(depth_ref=goal, depth_rate=0.0)
        dq = np.zeros(model.nv)
        converged = False
        for _ in range(max_ticks):
            res = ctrl.solve(model, dq)  # at the state of q (updated below / above)
            if not res.ok:
                raise ReachabilityError(
                    f"controller fault: {res.fault}",
                    field="plan",
                    value=_pose_text(T),
                    expected="a pose the controller can reach",
                )
            dq = res.dq
            q = model.integrate(q, dq, dt)
            model.update(q)
            lateral, angle, depth = target.deviations(model.p_tip, model.R_tip[:, 2])
            sigma_min = min(sigma_min, float(np.linalg.svd(model.J_tip, compute_uv=False)[-1]))
            margin = min(margin, float(model.limit_distance.min()))
            if lateral <= tol_lateral and angle <= tol_angle and abs(depth - goal) <= tol_depth:
                converged = True
                break
        what = "pre-entry point" if goal < 0 else "planned depth"
        if not converged:
            raise ReachabilityError(
                f"after {max_ticks} ticks: lateral {lateral * 1e3:.3f} mm, angle "
                f"{math.degrees(angle):.3f}°, depth {depth * 1e3:.3f} mm",
                field=f"plan ({what})",
                value=_pose_text(T),
                expected="a pose inside the arm's reachable workspace",
            )
        out.append(q.copy())
    if margin < min_joint_margin:
        raise ReachabilityError(
            f"a joint comes within {margin:.3f} rad of its limit",
            field="plan",
            value=_pose_text(T),
            expected=f"≥ {min_joint_margin} rad from every joint limit",
        )
    if sigma_min < min_sigma:
        raise ReachabilityError(
            f"tip Jacobian smallest singular value {sigma_min:.3f}",
            field="plan",
            value=_pose_text(T),
            expected=f"σ_min ≥ {min_sigma} (dexterous workspace, away from singularities)",
        )
    return ReachResult(out[0], out[1], margin, sigma_min)


class IKResult(NamedTuple):
    """Configuration [rad], final position error [m] and axis/orientation error [rad]."""

    q: Array
    position_error: float
    angle_error: float
    iterations: int


def solve_ik(
    model: RobotModel,
    frame: str,
    T_target: Array,
    q0: Array,
    *,
    axis_only: bool = False,
    q_ref: Array | None = None,
    iterations: int = 200,
    tol_position: float = 1e-7,
    tol_angle: float = 1e-6,
    damping: float = 1e-6,
    posture_gain: float = 0.02,
) -> IKResult:
    """Damped least-squares inverse kinematics of ``frame`` onto ``T_target`` (in ``base``).

    ``axis_only``: match the position and the frame's z axis only (5 DOF, roll free — a drill
    tip); otherwise the full pose.  The redundancy is pulled toward ``q_ref`` (default ``q0``)
    in the null space; joints are clipped to their limits.  Raises
    :class:`ReachabilityError` naming the pose when it does not converge.  The model's
    per-tick state is not touched (a private Pinocchio data).
    """
    T = validate_transform(T_target, "T_target")
    q = model.check_configuration(q0, "q0").copy()
    ref = q.copy() if q_ref is None else model.check_configuration(q_ref, "q_ref")
    fid = model.frame_id(frame)
    import pinocchio as pin

    data = model.model.createData()
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    z_t = T[:3, 2]
    pos_err = ang_err = math.inf
    it = 0
    for it in range(1, iterations + 1):  # noqa: B007 - reported in the result
        pin.computeJointJacobians(model.model, data, q)
        pin.updateFramePlacements(model.model, data)
        M = data.oMf[fid]
        J = pin.getFrameJacobian(model.model, data, fid, lwa)
        e_p = T[:3, 3] - M.translation
        if axis_only:
            z = M.rotation[:, 2]
            e_w = np.cross(z, z_t)
            s = float(np.linalg.norm(e_w))
            ang_err = math.atan2(s, float(z @ z_t))
            if s > 1e-12:
                e_w *= ang_err / s
            # the rotation about the current z axis is free: project it out
            P = np.eye(3) - np.outer(z, z)
            A = np.vstack([J[:3], P @ J[3:]])
        else:
            e_w = _log_rotation(T[:3, :3] @ M.rotation.T)
            ang_err = float(np.linalg.norm(e_w))
            A = J
        pos_err = float(np.linalg.norm(e_p))
        if pos_err <= tol_position and ang_err <= tol_angle:
            break
        e = np.concatenate([e_p, e_w])
        AAt = A @ A.T + damping * np.eye(6)
        A_pinv = A.T @ np.linalg.solve(AAt, np.eye(6))
        dq = A_pinv @ e + (np.eye(model.nv) - A_pinv @ A) @ (posture_gain * (ref - q))
        q = np.clip(q + dq, model.q_min, model.q_max)
    else:
        if pos_err > 1e3 * tol_position or ang_err > 1e3 * tol_angle:
            raise ReachabilityError(
                f"IK of '{frame}' did not converge: {pos_err * 1e3:.3f} mm, "
                f"{math.degrees(ang_err):.3f}° after {iterations} iterations",
                field=f"target of '{frame}'",
                value=_pose_text(T),
                expected="a pose inside the arm's reachable workspace",
            )
    return IKResult(q, pos_err, ang_err, it)


def _log_rotation(R: Array) -> Array:
    c = max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0))
    th = math.acos(c)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return 0.5 * w if th < 1e-9 else w * (th / (2.0 * math.sin(th)))
