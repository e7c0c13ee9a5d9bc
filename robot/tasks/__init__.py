"""QP tasks of the drill-axis controller (pink/mink style: an error and its Jacobian).

- :class:`LateralTask` — tip onto the planned axis (2 DOF)
- :class:`AxisAlignmentTask` — drill parallel to the planned axis (2 DOF, roll free)
- :class:`DepthTask` — depth along the axis following the feed reference (1 DOF)
- :class:`PostureTask` — redundancy resolution toward a reference configuration
- :class:`DampingTask` — joint-velocity regularisation
"""

from robot.tasks.axis_alignment import AxisAlignmentTask
from robot.tasks.base import Task
from robot.tasks.damping import DampingTask
from robot.tasks.depth import DepthTask
from robot.tasks.lateral import LateralTask
from robot.tasks.posture import PostureTask

__all__ = [
    "AxisAlignmentTask",
    "DampingTask",
    "DepthTask",
    "LateralTask",
    "PostureTask",
    "Task",
]
