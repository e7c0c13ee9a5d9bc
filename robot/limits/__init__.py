"""QP limits of the drill-axis controller: ``G dq ≤ h`` on the joint velocity.

- :class:`JointPositionLimit`, :class:`JointVelocityLimit`, :class:`JointAccelerationLimit`
  (box limits, intersected by the controller)
- :class:`DepthStopLimit` — the hard depth stop on the estimated depth (one row)
- :class:`SingularityGuard` — slows, then holds, the arm near a singularity (a soft box)
"""

from robot.limits.base import BoxLimit, Limit, feasible_box
from robot.limits.depth_stop import DepthStopLimit
from robot.limits.joint_acceleration import JointAccelerationLimit
from robot.limits.joint_position import JointPositionLimit
from robot.limits.joint_velocity import JointVelocityLimit
from robot.limits.singularity import SingularityGuard, task_sigma

__all__ = [
    "BoxLimit",
    "DepthStopLimit",
    "JointAccelerationLimit",
    "JointPositionLimit",
    "JointVelocityLimit",
    "Limit",
    "SingularityGuard",
    "feasible_box",
    "task_sigma",
]
