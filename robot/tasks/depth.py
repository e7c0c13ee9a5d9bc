"""Depth task: the tip's position along the planned axis follows the feed reference (1 DOF).

    e = z_pathᵀ (p_tip − o_path) − d_ref          [m]      (guidance "depth" minus reference)
    J = z_pathᵀ J_lin ,   ṙ = ḋ_ref (feed-forward, e.g. from a ruckig feed profile)

so the task asks for ``ḋ = ḋ_ref − gain·(d − d_ref)``; a moving axis (patient motion) adds
``z_pathᵀ v_axis`` to the feed-forward.  The reference lives in the shared
:class:`robot.target.PathTarget` (``depth_ref``, ``depth_rate``); negative depths are above
the entry point (approach / pre-entry standoff).  The planned depth is *not* enforced here:
the hard bound is :class:`robot.limits.depth_stop.DepthStopLimit`.
"""

from __future__ import annotations

import numpy as np

from planning.se3 import Array
from robot.model import RobotModel
from robot.target import PathTarget
from robot.tasks.base import Task


class DepthTask(Task):
    """Depth along the axis following ``target.depth_ref``.  Default weight 2.5e5 per m²
    (1 cost unit per 2 mm): the lateral and axis tasks win when they conflict."""

    name = "depth"

    def __init__(
        self,
        target: PathTarget,
        gain: float = 20.0,
        weight: float = 2.5e5,
        max_rate: float | None = 0.05,
    ) -> None:
        super().__init__(1, gain, weight, max_rate)
        self.target = target

    def depth(self, model: RobotModel) -> float:
        """Current tip depth [m] from forward kinematics against the target axis."""
        return self.target.tip_offsets(model)[2]

    def error(self, model: RobotModel) -> Array:
        return np.array([self.depth(model) - self.target.depth_ref])

    def jacobian(self, model: RobotModel) -> Array:
        return (self.target.z @ model.J_lin)[None, :]

    def reference_rate(self, model: RobotModel) -> Array | None:
        return np.array([self._feedforward(model)])

    def _feedforward(self, model: RobotModel) -> float:
        t = self.target
        if t.v_f == (0.0, 0.0, 0.0) and t.w_f == (0.0, 0.0, 0.0):
            return t.depth_rate
        vx, vy, vz = t.point_velocity(model.p_tip)
        z = t.z_f
        return t.depth_rate + z[0] * vx + z[1] * vy + z[2] * vz

    def fill(self, model: RobotModel, J_out: Array, r_out: Array) -> None:
        np.dot(self.target.z, model.J_lin, out=J_out[0])
        t = self.target
        r = self.gain * (t.tip_offsets(model)[2] - t.depth_ref) - self._feedforward(model)
        if self.max_rate is not None and abs(r) > self.max_rate:
            r = self.max_rate if r > 0 else -self.max_rate
        r_out[0] = r
