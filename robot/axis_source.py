"""Where the drilling loop's planned axis comes from: :class:`AxisSource` and its estimate.

:class:`AxisEstimate` is what a source knows at one tick (the axis in ``base``, the markers'
ages, the patient's velocity, the monitors' verdict, whether a frame was missed and how many
consistent frames the estimate rests on).  The tracker in the loop is
:class:`robot.tracked_axis.TrackedAxis`; the simulation's TRUE axis, for controller tests, is
:class:`robot.sim.ground_truth_axis.GroundTruthAxis` (simulation, so not here).  Re-exported by :mod:`robot.loop`.
Units: m, rad, s.
"""

from __future__ import annotations

import abc
from typing import NamedTuple

from planning.se3 import Array

#: ``AxisEstimate.settled_frames`` of a source that is always settled.
SETTLED = 1 << 30


class AxisEstimate(NamedTuple):
    """What the axis source knows at time ``t``.

    T_base_path: planned axis in ``base`` (4×4); tool_age / patient_age: age [s] of the latest
    usable pose of each marker; depth_estimate: tracked tip depth [m] for the depth stop
    (``None``: forward kinematics); velocity [m/s] / angular_velocity [rad/s]: motion of the
    path frame in ``base`` (feed-forward), or ``None``; moving: the patient is moving
    abruptly (a jerk): the loop pauses the feed until it settles.  monitors_ok: no
    independent monitor (:mod:`robot.monitors`) flags a fault; monitor_text: the failing
    one's verdict.  While a monitor fails the loop treats tracking as untrusted: the axis
    stays frozen in ``base`` and the supervisor holds.  overdue: the latest camera frame
    lacked a usable pose of a marker, or the next frame is late (the pose will be stale
    soon): the loop pauses the feed at once, a frame before the stale hold.  settled_frames:
    consecutive frames, both markers seen, over which the axis stayed consistent (frame to
    frame within the source's tolerances; :data:`SETTLED` for a source that is always
    settled): after tracking was untrusted the loop trusts it again only once this reaches
    its ``settle_frames``.
    """

    T_base_path: Array
    tool_age: float
    patient_age: float
    depth_estimate: float | None = None
    velocity: Array | None = None
    angular_velocity: Array | None = None
    moving: bool = False
    monitors_ok: bool = True
    monitor_text: str | None = None
    overdue: bool = False
    settled_frames: int = SETTLED


class AxisSource(abc.ABC):
    """Where the controller's planned axis comes from."""

    @abc.abstractmethod
    def estimate(self, t: float, q: Array) -> AxisEstimate:
        """The axis at time ``t`` [s] with the arm at ``q`` [rad]."""


__all__ = ["SETTLED", "AxisEstimate", "AxisSource"]
