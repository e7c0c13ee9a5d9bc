"""Depth stop: a hard bound on the ESTIMATED tip depth along the planned axis.

    d̂ + (z_pathᵀ J_lin dq) dt ≤ d_max ,     d_max = planned_depth − margin

linearised over the next control period, with ``d̂`` the estimated depth (the tracker's, set in
:attr:`robot.target.PathTarget.depth_estimate`; forward kinematics against the target axis
when ``None``).  The ``margin`` [m] covers the estimate's uncertainty (tracker noise ×
a coverage factor, latency × feed speed) so that the *true* depth never passes the plan.

In velocity form the row is ``G = z_pathᵀ J_lin`` (the depth rate per joint velocity) and,
with the remaining distance ``δ = d_max − d̂``,

- ``δ ≥ 0``: ``h = min(γ δ/dt, √(2 a_brake δ))`` — at most reach the stop in one tick, and
  never approach faster than a braking deceleration ``a_brake`` [m/s²] could stop the tip
  at the bound (a noisy estimate that dips below the truth then cannot let the tip surge);
- ``δ < 0`` (a noisy estimate beyond the stop): ``h = −min(γ |δ|/dt, max_backoff)`` — back
  off at a bounded speed instead of demanding an arbitrarily fast retraction;
- plus the patient's velocity along the axis at the tip, ``zᵀ v_path(p_tip)`` (the target's
  feed-forward twist): the depth is relative to the bone, so bone pushed onto the drill at
  ``v`` makes the arm give way at ``v`` (``ḋ = zᵀ (J_lin dq − v_path)``);
- with the acceleration limit given (``acceleration``), ``h`` is finally raised, if needed, to
  ``G·dq_prev − ½ Σ|G_i| a_max,i dt``: the row never asks for more deceleration along the
  axis than half of what the joint acceleration box allows, so the QP stays feasible.
  ``dq_prev`` [rad/s] is then given by the controller before each solve, as to the
  acceleration limit (:meth:`DepthStopLimit.set_last_integration`).

"""

from __future__ import annotations

import math

import numpy as np

from planning.errors import InputError
from planning.se3 import Array
from robot.limits.base import Limit
from robot.limits.joint_acceleration import JointAccelerationLimit
from robot.model import RobotModel
from robot.target import PathTarget


class DepthStopLimit(Limit):
    """``depth ≤ planned_depth − margin`` as one QP row."""

    name = "depth_stop"
    rows = 1

    def __init__(
        self,
        target: PathTarget,
        planned_depth: float,
        margin: float = 2e-4,
        gain: float = 1.0,
        max_backoff: float = 2e-3,
        a_brake: float = 0.5,
        acceleration: JointAccelerationLimit | None = None,
    ) -> None:
        self.target = target
        self.margin = _nonneg(margin, "DepthStopLimit.margin")
        self.max_backoff = _nonneg(max_backoff, "DepthStopLimit.max_backoff")
        self.a_brake = _nonneg(a_brake, "DepthStopLimit.a_brake")
        self.acceleration = acceleration
        self.uses_last_integration = acceleration is not None
        self.dq_prev = np.zeros(0 if acceleration is None else acceleration.nv)
        if not 0.0 < gain <= 1.0:
            raise InputError(field="DepthStopLimit.gain", value=gain, expected="in (0, 1]")
        self.gain = float(gain)
        self.planned_depth = 0.0
        self.set_planned_depth(planned_depth)

    def set_planned_depth(self, planned_depth: float) -> None:
        """Planned depth [m] below the entry point along the axis (> 0)."""
        d = float(planned_depth)
        if not np.isfinite(d) or d <= 0.0 or d > 0.05:
            raise InputError(field="planned_depth", value=planned_depth, expected="in (0, 0.05] m")
        self.planned_depth = d

    def set_last_integration(self, dq_prev: Array) -> None:
        """The joint velocity [rad/s] over the last period (copied; used with an
        acceleration limit)."""
        self.dq_prev[:] = dq_prev

    @property
    def max_depth(self) -> float:
        """The bound ``d_max`` [m] on the estimated depth."""
        return self.planned_depth - self.margin

    def estimated_depth(self, model: RobotModel) -> float:
        """``d̂`` [m]: the target's estimate, else forward kinematics against the axis."""
        est = self.target.depth_estimate
        if est is not None:
            return est
        return self.target.tip_offsets(model)[2]

    def rhs(self, model: RobotModel, dt: float, G: Array | None = None) -> float:
        """``h`` of the row (see the module docstring) [m/s]; ``G`` = the row, if computed."""
        delta = self.max_depth - self.estimated_depth(model)
        if delta >= 0.0:
            h = min(self.gain * delta / dt, math.sqrt(2.0 * self.a_brake * delta))
        else:
            h = -min(self.gain * -delta / dt, self.max_backoff)
        # the patient's motion along the axis under the tip (bone pushed onto the drill
        # makes this negative: the arm must give way at that speed to hold the depth)
        vx, vy, vz = self.target.point_velocity(model.p_tip)
        zx, zy, zz = self.target.z_f
        h += zx * vx + zy * vy + zz * vz
        acc = self.acceleration
        if acc is not None:
            if G is None:
                G = self.target.z @ model.J_lin
            floor = float(G @ self.dq_prev) - 0.5 * dt * float(np.abs(G) @ acc.a_max)
            h = max(h, floor)
        return h

    def inequalities(self, model: RobotModel, dt: float) -> tuple[Array, Array]:
        G = self.target.z @ model.J_lin
        return G[None, :], np.array([self.rhs(model, dt, G)])

    def fill(self, model: RobotModel, dt: float, G_out: Array, h_out: Array) -> None:
        np.dot(self.target.z, model.J_lin, out=G_out[0])
        h_out[0] = self.rhs(model, dt, G_out[0])


def _nonneg(value: float, name: str) -> float:
    v = float(value)
    if not np.isfinite(v) or v < 0:
        raise InputError(field=name, value=value, expected="a finite value ≥ 0 [m or m/s]")
    return v
