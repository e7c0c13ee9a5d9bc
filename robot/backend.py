"""Robot backend seam: the controller talks to an arm only through this interface.

:class:`RobotBackend` — read the joint state, command joint velocities, advance one control
period.  The PyBullet simulation (:class:`robot.sim.world.PyBulletBackend`) is one
implementation; a real arm's driver (e.g. a velocity interface at 1 kHz) would be another.
"""

from __future__ import annotations

import abc
from typing import NamedTuple

from planning.se3 import Array


class JointState(NamedTuple):
    """Joint positions [rad] and velocities [rad/s] at time ``t`` [s]."""

    t: float
    q: Array
    dq: Array


class RobotBackend(abc.ABC):
    """An arm driven by joint-velocity commands at a fixed period ``dt`` [s]."""

    dt: float
    joint_names: tuple[str, ...]

    @abc.abstractmethod
    def read_joints(self) -> JointState:
        """The current joint state."""

    @abc.abstractmethod
    def command_velocity(self, dq: Array) -> None:
        """Joint velocities [rad/s] to apply over the next period (clipped to the limits)."""

    @abc.abstractmethod
    def step(self) -> None:
        """Advance one control period (simulation) or wait for the next cycle (hardware)."""

    def stop(self) -> None:
        """Command zero velocity."""
        import numpy as np

        self.command_velocity(np.zeros(len(self.joint_names)))
