"""Damping task: Tikhonov regularisation of the joint velocity.

``e = 0``, ``J = I``: the task adds ``weight·‖dq‖²`` to the QP cost, which keeps the Hessian
positive definite at singular configurations and limits joint speeds where the other tasks
are badly conditioned (damped least squares).  Units of ``weight``: cost per (rad/s)².
"""

from __future__ import annotations

import numpy as np

from planning.se3 import Array
from robot.model import RobotModel
from robot.tasks.base import Task


class DampingTask(Task):
    """``weight·‖dq‖²`` (default 1 per (rad/s)²)."""

    name = "damping"
    constant_jacobian = True
    constant_rate = True

    def __init__(self, nv: int, weight: float = 1.0) -> None:
        super().__init__(nv, 0.0, weight)
        self._zero = np.zeros(self.dim)

    def error(self, model: RobotModel) -> Array:
        return self._zero.copy()

    def jacobian(self, model: RobotModel) -> Array:
        return np.eye(self.dim)

    def fill(self, model: RobotModel, J_out: Array, r_out: Array) -> None:
        J_out[:] = 0.0
        J_out.flat[:: self.dim + 1] = 1.0
        r_out[:] = 0.0

    def fill_rate(self, model: RobotModel, r_out: Array) -> None:
        pass  # the rate stays 0 (written once by fill)
