"""Joint acceleration limits, given the previous velocity command.

``|dq − dq_prev| ≤ a_max·dt`` (finite-difference acceleration), plus the braking-distance
bound of pink's AccelerationLimit [Flacco 2015, Del Prete 2018]: a joint moving toward a
position limit must be able to stop before it,
``−√(2 a_max (q − q_min)) ≤ dq ≤ √(2 a_max (q_max − q))``.
``dq_prev`` [rad/s] is given each tick by the controller, explicitly
(:meth:`JointAccelerationLimit.set_last_integration`, as pink's ``AccelerationLimit``).
"""

from __future__ import annotations

import numpy as np

from planning.se3 import Array
from robot.limits.base import BoxLimit
from robot.model import RobotModel


class JointAccelerationLimit(BoxLimit):
    """Bounds from ``a_max`` [rad/s²] (the model's, or a given array)."""

    name = "joint_acceleration"
    uses_last_integration = True

    def __init__(self, model: RobotModel, a_max: Array | None = None, braking: bool = True) -> None:
        super().__init__(model.nv)
        self.a_max = np.array(model.a_max if a_max is None else a_max, dtype=float)
        self.braking = bool(braking)
        self.dq_prev = np.zeros(self.nv)
        self._S = np.array([[1.0], [-1.0]])
        self._two_a = 2.0 * self.a_max
        # beyond this distance [rad] to every limit the braking bound exceeds v_max: skip it
        self._brake_distance = float(np.max(model.v_max**2 / self._two_a))
        self._B = np.zeros((2, self.nv))
        self._dt = -1.0
        self._a_dt = np.zeros(self.nv)

    def set_last_integration(self, dq_prev: Array) -> None:
        """The velocity [rad/s] commanded (or measured) over the last period (copied)."""
        self.dq_prev[:] = dq_prev

    def upper(self, model: RobotModel, dt: float) -> Array:
        U = self._U
        np.multiply(self._S, self.dq_prev, out=U)  # [dq_prev; −dq_prev]
        if dt != self._dt:
            np.multiply(self.a_max, dt, out=self._a_dt)
            self._dt = dt
        U += self._a_dt
        D = model.limit_distance  # [q_max − q; q − q_min]
        if self.braking and D.min() < self._brake_distance:
            B = self._B
            np.maximum(D, 0.0, out=B)  # outside a limit: no motion further out
            B *= self._two_a
            np.sqrt(B, out=B)
            np.minimum(U, B, out=U)
        return U

    def hard_upper(self, model: RobotModel, dt: float) -> Array:
        """The finite-difference acceleration box ``|dq − dq_prev| ≤ a_max·dt`` alone (the
        braking bound is soft: it may conflict with it near a limit)."""
        H = np.multiply(self._S, self.dq_prev)
        H += self.a_max * dt
        return H
