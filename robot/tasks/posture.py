"""Posture task: resolve the arm's redundancy toward a reference configuration.

The path tasks use 5 of the 7 joint DOF (lateral 2 + axis 2 + depth 1; roll about the drill
is free), so 2 DOF remain.  The posture task ``e = q − q_ref`` [rad], ``J = I`` with a small
weight pulls them toward ``q_ref`` (e.g. a configuration that keeps the tool marker facing the
camera and the joints mid-range) without disturbing the path tasks: with the default weights
a 1 rad posture error biases the tip by ~1e-8 m.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from planning.errors import ShapeError
from planning.se3 import Array
from robot.model import RobotModel
from robot.tasks.base import Task


class PostureTask(Task):
    """``q → q_ref`` in the null space of the heavier tasks (weight 1 per (rad/s)²)."""

    name = "posture"
    constant_jacobian = True

    def __init__(
        self, q_ref: ArrayLike, gain: float = 2.0, weight: float | ArrayLike = 1.0
    ) -> None:
        q_ref = np.asarray(q_ref, dtype=float)
        super().__init__(q_ref.shape[0] if q_ref.ndim == 1 else 0, gain, weight)
        self.q_ref = np.zeros(self.dim)
        self.set_reference(q_ref)

    def set_reference(self, q_ref: ArrayLike) -> None:
        """New reference configuration [rad]."""
        q_ref = np.asarray(q_ref, dtype=float)
        if q_ref.shape != (self.dim,) or not np.all(np.isfinite(q_ref)):
            raise ShapeError(field="q_ref", value=q_ref, expected=f"{self.dim} finite values")
        self.q_ref[:] = q_ref

    def error(self, model: RobotModel) -> Array:
        return model.q - self.q_ref

    def jacobian(self, model: RobotModel) -> Array:
        return np.eye(self.dim)

    def fill(self, model: RobotModel, J_out: Array, r_out: Array) -> None:
        J_out[:] = 0.0
        J_out.flat[:: self.dim + 1] = 1.0
        self.fill_rate(model, r_out)

    def fill_rate(self, model: RobotModel, r_out: Array) -> None:
        np.subtract(model.q, self.q_ref, out=r_out)
        r_out *= self.gain
