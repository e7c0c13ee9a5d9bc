"""Joint position limits as velocity bounds.

``q_min ≤ q + dq·dt ≤ q_max``, softened by a gain ``γ ∈ (0, 1]`` as in pink's
ConfigurationLimit: ``γ (q_min − q)/dt ≤ dq ≤ γ (q_max − q)/dt``.  With ``γ < 1`` a joint
approaches its limit geometrically and never lands on it.  The limits come from the URDF via
:class:`robot.model.RobotModel`, shrunk by an optional ``margin`` [rad].
"""

from __future__ import annotations

import numpy as np

from planning.errors import InputError
from planning.se3 import Array
from robot.limits.base import BoxLimit
from robot.model import RobotModel


class JointPositionLimit(BoxLimit):
    """Velocity bounds that keep ``q`` inside ``[q_min + margin, q_max − margin]``."""

    name = "joint_position"

    def __init__(self, model: RobotModel, gain: float = 0.5, margin: float = 0.0) -> None:
        super().__init__(model.nv)
        if not 0.0 < gain <= 1.0:
            raise InputError(field="JointPositionLimit.gain", value=gain, expected="in (0, 1]")
        if not 0.0 <= margin < 0.5 * float(np.min(model.q_max - model.q_min)):
            raise InputError(
                field="JointPositionLimit.margin",
                value=margin,
                expected="≥ 0 and less than half the smallest joint range [rad]",
            )
        self.gain = float(gain)
        self.margin = float(margin)
        self.q_min = model.q_min + margin
        self.q_max = model.q_max - margin

    def upper(self, model: RobotModel, dt: float) -> Array:
        U = self._U
        if self.margin:
            np.subtract(model.limit_distance, self.margin, out=U)
            U *= self.gain / dt
        else:  # [q_max − q; q − q_min] · γ/dt
            np.multiply(model.limit_distance, self.gain / dt, out=U)
        return U
