"""Joint velocity limits: ``−v_max ≤ dq ≤ v_max`` [rad/s] (URDF ``<limit velocity>``),
optionally scaled down (``scale ∈ (0, 1]``) for work near the patient."""

from __future__ import annotations

from planning.errors import InputError
from planning.se3 import Array
from robot.limits.base import BoxLimit
from robot.model import RobotModel


class JointVelocityLimit(BoxLimit):
    """``|dq_i| ≤ scale · v_max,i``."""

    name = "joint_velocity"
    constant = True

    def __init__(self, model: RobotModel, scale: float = 1.0) -> None:
        super().__init__(model.nv)
        if not 0.0 < scale <= 1.0:
            raise InputError(field="JointVelocityLimit.scale", value=scale, expected="in (0, 1]")
        self.scale = float(scale)
        self._U[0] = scale * model.v_max
        self._U[1] = scale * model.v_max

    def upper(self, model: RobotModel, dt: float) -> Array:
        return self._U

    def hard_upper(self, model: RobotModel, dt: float) -> Array:
        """The velocity box is physical (the whole of it)."""
        return self._U
