"""The supervisor's vocabulary: states, observations, commands, typed causes and settings.

:class:`State` (the design card's states), :class:`Observation` (what it sees per tick),
:class:`Command` (what it decides), :class:`Cause` / :class:`Reason` (why it changed state —
the cause and its figures as fields; the message is composed from them), :class:`Transition`,
and the settings: :class:`SupervisorLimits` (times and tolerances, independent of the plan)
and :class:`SupervisorConfig` (the plan's depth, the depth-stop margin and the standoff with
those limits).  The state machine is :class:`robot.supervisor.Supervisor`.  Units: s, m, rad.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass

from planning.errors import InputError
from robot.monitors import stale_threshold

#: The design's tracker: 20 ms latency at 60 Hz.
TRACKER_LATENCY = 0.020
TRACKER_PERIOD = 1.0 / 60.0


class State(str, enum.Enum):
    IDLE = "idle"
    APPROACH = "approach"
    ALIGN = "align"
    DRILL = "drill"
    DWELL = "dwell"
    RETRACT = "retract"
    DONE = "done"
    HOLD = "hold"
    FAULT = "fault"


#: States in which the arm is working near the patient (stale tracking → hold).
ACTIVE = frozenset({State.APPROACH, State.ALIGN, State.DRILL, State.DWELL})


@dataclass(frozen=True)
class Observation:
    """What the supervisor sees at one control tick.

    t: time [s]; tool_age / patient_age: age [s] of the latest usable pose of each marker
    (``inf`` if none); lateral [m], angle [rad], depth [m]: the tip relative to the planned
    axis (estimates; depth < 0 above the entry); solver_ok: the last QP solve succeeded;
    joints_ok: all joints inside their limits; feed_done: the feed profile reached its end.
    monitor_ok: no independent monitor (:mod:`robot.monitors`: camera pose, tool tip) flags a
    fault; monitor_text: the failing monitor's verdict (for the hold's reason).
    force_ok: the flange's force/torque sensor within its limits
    (:class:`robot.force_monitor.ForceMonitor`); force_text: its verdict.
    settled: the tracked axis rests on enough consistent frames since tracking was last
    untrusted (:class:`robot.loop.DrillLoop`'s ``settle_frames``); unsettled counts as stale.
    dexterity_ok: the singularity guard is not holding the arm
    (:class:`robot.limits.SingularityGuard`, the drill task's σ above its hold threshold).
    """

    t: float
    tool_age: float
    patient_age: float
    lateral: float
    angle: float
    depth: float
    solver_ok: bool = True
    joints_ok: bool = True
    feed_done: bool = False
    monitor_ok: bool = True
    monitor_text: str | None = None
    force_ok: bool = True
    force_text: str | None = None
    settled: bool = True
    dexterity_ok: bool = True


@dataclass(frozen=True)
class Command:
    """The supervisor's decision for this tick.

    state: the state after this tick.  hold: command zero velocity (stop) instead of the QP.
    feed: the feed reference may advance (drill only).  retract: drive back to the standoff.
    """

    state: State
    hold: bool
    feed: bool
    retract: bool


class Cause(str, enum.Enum):
    """Why the supervisor changed state (the value is the message's stem)."""

    OPERATOR_START = "operator start"
    OPERATOR_ABORT = "operator abort"
    OPERATOR_RESET = "operator reset"
    OPERATOR_HOLD = "operator hold"
    AT_PRE_ENTRY = "at pre-entry pose"
    ALIGNED = "aligned"
    PLANNED_DEPTH = "planned depth reached"
    DWELL_COMPLETE = "dwell complete"
    RETRACTED = "retracted to standoff"
    STALE_TRACKING = "stale tracking"
    SOLVER_FAULT = "solver fault"
    JOINT_LIMIT = "joint limit"
    SINGULARITY = "singularity"
    DEPTH_BEYOND_PLAN = "depth stop"
    LATERAL_DEVIATION = "lateral deviation"
    ANGLE_DEVIATION = "angle deviation"
    TRACKING_LOST = "tracking lost"
    RESUME = "resume"
    EXTERNAL = "external fault"
    MONITOR = "monitor fault"
    FORCE = "force limit"
    UNSETTLED = "tracking not settled"
    AXIS_MISMATCH = "tracked axis off the drill's axis at resume"

    @property
    def retryable(self) -> bool:
        """A retraction a restart may recover from (a patient's jerk, a long occlusion)."""
        return self in _RETRYABLE


_RETRYABLE = frozenset(
    {
        Cause.LATERAL_DEVIATION,
        Cause.ANGLE_DEVIATION,
        Cause.TRACKING_LOST,
        Cause.FORCE,
        Cause.AXIS_MISMATCH,
    }
)


@dataclass(frozen=True)
class Reason:
    """A :class:`Cause` with the figures behind it; :attr:`message` is composed from them.

    value: the figure that triggered it — lateral [m], angle [rad], depth [m], or how long
    [s] a fault or loss of tracking lasted (``None`` if none).  ages: ``(tool, patient)``
    pose ages [s] of a stale-tracking hold.  during: the state a persisting fault interrupted
    (retract).  after: the hold's reason a resume follows.  text: free text of an operator
    abort or an external fault (e.g. an exception in the loop).  angle: the angle [rad] that
    came with a lateral figure (an axis mismatch at resume).
    """

    cause: Cause
    value: float | None = None
    ages: tuple[float, float] | None = None
    during: State | None = None
    after: Reason | None = None
    text: str | None = None
    angle: float | None = None

    @property
    def message(self) -> str:
        """The human-readable cause, composed from the fields."""
        c, v = self.cause, self.value
        if c is Cause.MONITOR and v is not None:
            return f"{c.value} for {v:.3f} s" + ("" if self.text is None else f": {self.text}")
        if self.text is not None:
            return f"{c.value}: {self.text}" if c in (Cause.MONITOR, Cause.FORCE) else self.text
        if c is Cause.STALE_TRACKING and self.ages is not None:
            tool, patient = self.ages
            return f"stale tracking (tool {tool * 1e3:.0f} ms, patient {patient * 1e3:.0f} ms)"
        if c in (Cause.SOLVER_FAULT, Cause.JOINT_LIMIT, Cause.SINGULARITY):
            if self.during is not None:
                return f"{c.value} during {self.during.value}"
            if v is not None:
                return f"{c.value} for {v:.3f} s"
            return c.value
        if c is Cause.DEPTH_BEYOND_PLAN and v is not None:
            return f"depth stop: depth {v * 1e3:.3f} mm beyond plan"
        if c is Cause.LATERAL_DEVIATION and v is not None:
            return f"lateral deviation {v * 1e3:.3f} mm"
        if c is Cause.ANGLE_DEVIATION and v is not None:
            return f"angle deviation {math.degrees(v):.2f} deg"
        if c is Cause.AXIS_MISMATCH and v is not None:
            a = 0.0 if self.angle is None else math.degrees(self.angle)
            return f"{c.value}: lateral {v * 1e3:.3f} mm, angle {a:.2f} deg"
        if c is Cause.TRACKING_LOST and v is not None:
            return f"tracking lost for {v:.3f} s"
        if c is Cause.RESUME and self.after is not None:
            return f"resume after {self.after.message}"
        return c.value

    def __str__(self) -> str:
        return self.message


@dataclass(frozen=True)
class Transition:
    """One state change at ``t`` [s] and its :class:`Reason` (``cause``: its message)."""

    t: float
    from_state: State
    to_state: State
    reason: Reason

    @property
    def cause(self) -> str:
        """The reason's message."""
        return self.reason.message


def _check_limits(obj: object, cls: str) -> None:
    for name, value in obj.__dict__.items():
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise InputError(field=f"{cls}.{name}", value=value, expected="a finite value ≥ 0")
    if obj.stale_time <= 0:  # type: ignore[attr-defined]
        raise InputError(field=f"{cls}.stale_time", value=0, expected="> 0 s")


@dataclass(frozen=True)
class SupervisorLimits:
    """The supervisor's times and tolerances [s, m, rad], independent of the plan.

    stale_time: a pose older than this holds (default
    :func:`robot.monitors.stale_threshold` of the design's tracker: 20 ms latency + two
    16.7 ms frame periods (one missed frame tolerated) + a 5 ms margin = 58.3 ms;
    :meth:`for_tracker` derives it for another); retract_after: tracking lost this long
    retracts; resume_time: all fresh/ok this long resumes; fault_after: a solver/joint fault
    this long faults.  monitor_retract_after: a monitor failing this long in a hold with the
    bur in bone retracts (default 5 s: the time the operator has to re-register the camera
    after a bump — the fault campaign's simulated operator needs ~0.6 s, a person pressing
    hold and re-registering from frames of the arm at rest a few seconds; beyond it the bur
    stays no longer in bone with the arm frozen in ``base`` while the jaw moves on).  Out of
    bone the hold may last.  resume_lateral / resume_angle: a hold that interrupted drill /
    dwell with the bur in bone resumes only if the tip is within ``resume_lateral``
    of the tracked axis and the drill within ``resume_angle`` of it (the QP's correction
    sideways in bone is at most that); otherwise it retracts along the drill's own axis.
    surface_margin: the bur counts as in bone from this far above the estimated surface
    (default 0.5 mm: the served depth's error bound, as
    :attr:`robot.lateral_admittance.AdmittanceParams.surface_margin`; a NaN depth counts as
    in bone).  approach_* / align_*: tolerances to leave approach / align (align for
    ``settle_time``).  depth_tol: dwell this close to the stop; dwell_time; retract_tol: done
    this close to the standoff.  max_lateral / max_angle / max_overshoot: deviations that
    retract while drilling.
    """

    stale_time: float = stale_threshold(TRACKER_LATENCY, TRACKER_PERIOD)
    retract_after: float = 0.5
    monitor_retract_after: float = 5.0
    resume_time: float = 0.02
    fault_after: float = 0.2
    resume_lateral: float = 2.5e-4
    resume_angle: float = math.radians(1.0)
    surface_margin: float = 5e-4
    approach_lateral: float = 1e-3
    approach_angle: float = math.radians(2.0)
    approach_depth: float = 1e-3
    align_lateral: float = 5e-5
    align_angle: float = math.radians(0.1)
    settle_time: float = 0.1
    depth_tol: float = 5e-5
    dwell_time: float = 0.3
    retract_tol: float = 5e-4
    max_lateral: float = 5e-4
    max_angle: float = math.radians(2.0)
    max_overshoot: float = 1e-4

    def __post_init__(self) -> None:
        _check_limits(self, "SupervisorLimits")

    @classmethod
    def for_tracker(
        cls, latency: float, period: float, missed_frames: int = 1, margin: float = 5e-3, **kw
    ) -> SupervisorLimits:
        """The limits with ``stale_time`` derived from a tracker's ``latency`` and frame
        ``period`` [s] (:func:`robot.monitors.stale_threshold`); ``kw``: other fields."""
        return cls(stale_time=stale_threshold(latency, period, missed_frames, margin), **kw)


_L = SupervisorLimits


@dataclass(frozen=True)
class SupervisorConfig:
    """The plan's depth and standoff [m] with the :class:`SupervisorLimits` [s, m, rad].
    ``planned_depth`` and ``depth_margin`` must match the controller's depth stop."""

    planned_depth: float
    depth_margin: float = 2e-4
    standoff: float = 5e-3
    stale_time: float = _L.stale_time
    retract_after: float = _L.retract_after
    monitor_retract_after: float = _L.monitor_retract_after
    resume_time: float = _L.resume_time
    fault_after: float = _L.fault_after
    resume_lateral: float = _L.resume_lateral
    resume_angle: float = _L.resume_angle
    surface_margin: float = _L.surface_margin
    approach_lateral: float = _L.approach_lateral
    approach_angle: float = _L.approach_angle
    approach_depth: float = _L.approach_depth
    align_lateral: float = _L.align_lateral
    align_angle: float = _L.align_angle
    settle_time: float = _L.settle_time
    depth_tol: float = _L.depth_tol
    dwell_time: float = _L.dwell_time
    retract_tol: float = _L.retract_tol
    max_lateral: float = _L.max_lateral
    max_angle: float = _L.max_angle
    max_overshoot: float = _L.max_overshoot

    def __post_init__(self) -> None:
        _check_limits(self, "SupervisorConfig")
        if self.planned_depth <= self.depth_margin:
            raise InputError(
                field="SupervisorConfig.planned_depth",
                value=self.planned_depth,
                expected=f"> depth_margin ({self.depth_margin:g} m)",
            )

    @classmethod
    def for_plan(
        cls,
        planned_depth: float,
        depth_margin: float,
        standoff: float,
        limits: SupervisorLimits | None = None,
    ) -> SupervisorConfig:
        """The configuration of a plan's depth, the depth stop's margin and the standoff [m]
        with ``limits`` (default :class:`SupervisorLimits`)."""
        lim = SupervisorLimits() if limits is None else limits
        return cls(planned_depth, depth_margin, standoff, **dataclasses.asdict(lim))

    @property
    def limits(self) -> SupervisorLimits:
        """The plan-independent part."""
        names = [f.name for f in dataclasses.fields(SupervisorLimits)]
        return SupervisorLimits(**{n: getattr(self, n) for n in names})


__all__ = [
    "ACTIVE",
    "Cause",
    "Command",
    "Observation",
    "Reason",
    "State",
    "SupervisorConfig",
    "SupervisorLimits",
    "Transition",
]
