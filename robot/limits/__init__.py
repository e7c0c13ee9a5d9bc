"""QP limits of the drill-axis controller: ``G dq ≤ h`` on the joint velocity.

- :class:`JointPositionLimit`, :class:`JointVelocityLimit`, :class:`JointAccelerationLimit`
  (box limits, intersected by the controller)
- :class:`DepthStopLimit` — the hard depth stop on the estimated depth (one row)
"""

from robot.limits.base import BoxLimit, Limit, feasible_box
from robot.limits.depth_stop import DepthStopLimit
from robot.limits.joint_acceleration import JointAccelerationLimit
from robot.limits.joint_position import JointPositionLimit
from robot.limits.joint_velocity import JointVelocityLimit

__all__ = [
    "BoxLimit",
    "DepthStopLimit",
    "JointAccelerationLimit",
    "JointPositionLimit",
    "JointVelocityLimit",
    "Limit",
    "feasible_box",
]
