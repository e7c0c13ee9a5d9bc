"""Lateral task: bring the drill tip onto the planned axis (2 DOF).

The error is the tip's offset from the axis in the path frame,

    e = [x_pathᵀ; y_pathᵀ] (p_tip − o_path)        [m],  ‖e‖ = the guidance "lateral"

(DESIGN.md guidance: lateral = √(x² + y²) of the tip in ``path``), and its Jacobian is the
same projection of the tip's linear Jacobian, ``J = [x_pathᵀ; y_pathᵀ] J_lin`` (exact: the
error is linear in the tip position for a fixed axis).  When the axis moves (patient motion,
:attr:`PathTarget.v_f` / ``w_f``), the feed-forward ``ṙ = [x_pathᵀ; y_pathᵀ] v_axis`` with
``v_axis`` the velocity of the path point under the tip removes the tracking lag ``v/gain``.  Motion along the axis is left to
:class:`robot.tasks.depth.DepthTask`.
"""

from __future__ import annotations

import numpy as np

from planning.se3 import Array
from robot.model import RobotModel
from robot.target import PathTarget
from robot.tasks.base import Task


class LateralTask(Task):
    """Tip onto the planned axis.  Default weight: 1 cost unit per mm², i.e. 1e6 per m²."""

    name = "lateral"

    def __init__(
        self,
        target: PathTarget,
        gain: float = 20.0,
        weight: float = 1e6,
        max_rate: float | None = 0.05,
    ) -> None:
        super().__init__(2, gain, weight, max_rate)
        self.target = target

    def error(self, model: RobotModel) -> Array:
        x, y, _ = self.target.tip_offsets(model)
        return np.array([x, y])

    def jacobian(self, model: RobotModel) -> Array:
        return self.target.P_lat @ model.J_lin

    def reference_rate(self, model: RobotModel) -> Array | None:
        fx, fy = self._feedforward(model)
        return np.array([fx, fy])

    def _feedforward(self, model: RobotModel) -> tuple[float, float]:
        t = self.target
        if t.v_f == (0.0, 0.0, 0.0) and t.w_f == (0.0, 0.0, 0.0):
            return 0.0, 0.0
        vx, vy, vz = t.point_velocity(model.p_tip)
        x, y = t.x_f, t.y_f
        return x[0] * vx + x[1] * vy + x[2] * vz, y[0] * vx + y[1] * vy + y[2] * vz

    def fill(self, model: RobotModel, J_out: Array, r_out: Array) -> None:
        np.dot(self.target.P_lat, model.J_lin, out=J_out)
        x, y, _ = self.target.tip_offsets(model)
        self._put_rate2(r_out, x, y, *self._feedforward(model))
