"""Which retract leaves at the fast escape profile: bone moving under the bur.

A retract leaves straight out along the drill's axis (:class:`robot.safe_motion.RetractAxis`);
its speed is a choice.  The ordinary retract (after the dwell, after lost tracking) is slow
(the loop's ``retract_speed``, 5 mm/s).  When the bone itself is moving under the bur — pushed
onto it (the force monitor), or jerked sideways — every millisecond in bone is sideways travel
the hole's wall is cut by (issue 14: a jerk of up to 5 mm at up to 80 mm/s in any direction),
so the retract leaves at :data:`ESCAPE` (:func:`escapes`):

* a force fault (:attr:`robot.supervisor.Cause.FORCE`: bone pushed onto the bur, a lateral
  force or its rate, the lateral admittance's unconfirmed offset) — always;
* a deviation or a failed check that retracts **while the patient is seen jerking**: the
  tracker's manoeuvre / jerk monitor (``AxisEstimate.moving``) or the lateral admittance
  following the wall (its offset non-zero: the flange's force shows the bone moving), with the
  causes of :data:`JERK_CAUSES` (a lateral or angle deviation, an axis mismatch at resume, the
  depth stop, a solver fault, a monitor): the deviation *is* the jerk seen late.

Without a jerk those causes keep the slow retract (a slow drift off the axis, ordinary
drilling's behaviour unchanged).  :data:`ESCAPE`: 100 mm/s, 5 m/s², 1000 m/s³ along the axis
— faster than a jaw's jerk of 80 mm/s peak, its acceleration reached within 5 ms (at 2 m/s²
and 200 m/s³ it took 10 ms and 1.5 mm of bone took ~40 ms to leave: the fault campaign's
jerks dragged the bur sideways meanwhile).  The arm's joint limits give ~3.5 m/s² (the tool's
orientation held, a typical drilling pose) to ~16 m/s² (the joints' sum, any orientation) at
the tip along the drill; the QP's acceleration bounds act on the escape as on any reference,
so where the arm cannot follow it the depth lags, the joint limits hold.  Units: m, s.
"""

from __future__ import annotations

from planning.trajectory import FeedLimits
from robot.supervisor import Cause, Reason

#: The retract after a force fault or during a jerk: out along the axis at up to 100 mm/s,
#: 5 m/s², 1000 m/s³ — faster than a jaw's jerk of 80 mm/s peak (module docstring).
ESCAPE = FeedLimits(retract_rate=0.1, retract_acceleration=5.0, retract_jerk=1000.0)

#: The retracts that escape while the patient is seen jerking (module docstring).
JERK_CAUSES = frozenset(
    {
        Cause.LATERAL_DEVIATION,
        Cause.ANGLE_DEVIATION,
        Cause.AXIS_MISMATCH,
        Cause.DEPTH_BEYOND_PLAN,
        Cause.SOLVER_FAULT,
        Cause.MONITOR,
        Cause.UNSETTLED,
    }
)


def escapes(reason: Reason | None, jerking: bool) -> bool:
    """The retract for ``reason`` leaves at :data:`ESCAPE` (module docstring); ``jerking``: the
    patient is seen jerking (the tracker's verdict or the admittance following the wall)."""
    if reason is None:
        return False
    return reason.cause is Cause.FORCE or (jerking and reason.cause in JERK_CAUSES)


__all__ = ["ESCAPE", "JERK_CAUSES", "escapes"]
