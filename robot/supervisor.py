"""Safety supervisor of robot-held drilling: a state machine over per-tick observations.

States (design card): ``idle → approach → align → drill → dwell → retract → done``, plus
``hold`` and ``fault``.

- **approach**: the runner drives the tip to the pre-entry pose (on the planned axis,
  ``standoff`` above the entry).  → *align* once within the approach tolerances.
- **align**: fine alignment at the pre-entry pose.  → *drill* after lateral and angle stay
  within the alignment tolerances for ``settle_time``.
- **drill**: the feed reference advances.  → *dwell* when the depth reaches the stop
  (``planned_depth − depth_margin − depth_tol``) or the feed profile is done.
- **dwell**: the feed holds at depth for ``dwell_time`` → *retract*.
- **retract**: back to the pre-entry standoff → *done*.  Stale tracking does not stop a
  retraction (the runner freezes the last axis in ``base`` and backs out along it on the
  robot's own kinematics); a solver fault lasting ``fault_after`` → *fault*.
- **hold**: zero velocity.  Entered from approach/align/drill/dwell on stale tracking (either
  marker's pose older than ``stale_time``, default 50 ms — the very tick it happens),
  on a solver fault or a joint-limit fault.  Resumes the interrupted state once everything is
  fresh/ok again for ``resume_time``; retracts if tracking stays lost for ``retract_after``;
  a solver/joint fault lasting ``fault_after`` ends in *fault*.
- **fault**: terminal stop (zero velocity) until :meth:`Supervisor.reset`.

During *drill* and *dwell*, a lateral deviation above ``max_lateral`` or an angle above
``max_angle`` → *retract*; an estimated depth beyond ``planned_depth + max_overshoot`` →
*retract* (the QP's hard depth stop should make that impossible; this is the second layer).

Every transition is recorded as a :class:`Transition` (time, from, to, :class:`Reason`) and
logged.  A :class:`Reason` carries its :class:`Cause` and the figures that triggered it as
fields; its :attr:`Reason.message` (the logged and reported text) is composed from them, so
callers decide on ``reason.cause`` (e.g. :attr:`Cause.retryable`), never on the text.
The supervisor only decides; the runner maps :class:`Command` to controller references
(pre-entry depth, feed, hold) — so it is testable alone with synthetic :class:`Observation` s.
Units: s, m, rad.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math
from dataclasses import dataclass, field

from planning.errors import InputError, ProcedureOrderError

log = logging.getLogger(__name__)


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
    AT_PRE_ENTRY = "at pre-entry pose"
    ALIGNED = "aligned"
    PLANNED_DEPTH = "planned depth reached"
    DWELL_COMPLETE = "dwell complete"
    RETRACTED = "retracted to standoff"
    STALE_TRACKING = "stale tracking"
    SOLVER_FAULT = "solver fault"
    JOINT_LIMIT = "joint limit"
    DEPTH_BEYOND_PLAN = "depth stop"
    LATERAL_DEVIATION = "lateral deviation"
    ANGLE_DEVIATION = "angle deviation"
    TRACKING_LOST = "tracking lost"
    RESUME = "resume"
    EXTERNAL = "external fault"

    @property
    def retryable(self) -> bool:
        """A retraction a restart may recover from (a patient's jerk, a long occlusion)."""
        return self in _RETRYABLE


_RETRYABLE = frozenset({Cause.LATERAL_DEVIATION, Cause.ANGLE_DEVIATION, Cause.TRACKING_LOST})


@dataclass(frozen=True)
class Reason:
    """A :class:`Cause` with the figures behind it; :attr:`message` is composed from them.

    value: the figure that triggered it — lateral [m], angle [rad], depth [m], or how long
    [s] a fault or loss of tracking lasted (``None`` if none).  ages: ``(tool, patient)``
    pose ages [s] of a stale-tracking hold.  during: the state a persisting fault interrupted
    (retract).  after: the hold's reason a resume follows.  text: free text of an operator
    abort or an external fault (e.g. an exception in the loop).
    """

    cause: Cause
    value: float | None = None
    ages: tuple[float, float] | None = None
    during: State | None = None
    after: Reason | None = None
    text: str | None = None

    @property
    def message(self) -> str:
        """The human-readable cause, composed from the fields."""
        c, v = self.cause, self.value
        if self.text is not None:
            return self.text
        if c is Cause.STALE_TRACKING and self.ages is not None:
            tool, patient = self.ages
            return f"stale tracking (tool {tool * 1e3:.0f} ms, patient {patient * 1e3:.0f} ms)"
        if c in (Cause.SOLVER_FAULT, Cause.JOINT_LIMIT):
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

    stale_time: a pose older than this holds; retract_after: tracking lost this long
    retracts; resume_time: all fresh/ok this long resumes; fault_after: a solver/joint fault
    this long faults.  approach_* / align_*: tolerances to leave approach / align (align for
    ``settle_time``).  depth_tol: dwell this close to the stop; dwell_time; retract_tol: done
    this close to the standoff.  max_lateral / max_angle / max_overshoot: deviations that
    retract while drilling.
    """

    stale_time: float = 0.05
    retract_after: float = 0.5
    resume_time: float = 0.02
    fault_after: float = 0.2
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
    resume_time: float = _L.resume_time
    fault_after: float = _L.fault_after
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


@dataclass
class Supervisor:
    """The state machine (see the module docstring)."""

    config: SupervisorConfig
    state: State = State.IDLE
    transitions: list[Transition] = field(default_factory=list)
    resume_state: State | None = None
    hold_reason: Reason | None = None
    abort_reason: Reason | None = None
    _since: float = 0.0  # time the current state was entered
    _stale_since: float | None = None
    _fault_since: float | None = None
    _ok_since: float | None = None
    _aligned_since: float | None = None

    @property
    def hold_cause(self) -> str | None:
        """Message of the current (or last) hold's reason."""
        return None if self.hold_reason is None else self.hold_reason.message

    @property
    def abort_cause(self) -> str | None:
        """Message of the reason the procedure was aborted, or ``None``."""
        return None if self.abort_reason is None else self.abort_reason.message

    # --- operator commands -------------------------------------------------------------

    def start(self, t: float) -> None:
        """Begin the procedure (idle → approach)."""
        if self.state is not State.IDLE:
            raise ProcedureOrderError(
                field="supervisor.start", value=self.state.value, expected="state idle"
            )
        self._go(t, State.APPROACH, Reason(Cause.OPERATOR_START))

    def abort(self, t: float, cause: str | None = None) -> None:
        """Retract now (from any working state or hold); ``cause``: the operator's text."""
        if self.state in ACTIVE or self.state is State.HOLD:
            self.abort_reason = Reason(Cause.OPERATOR_ABORT, text=cause)
            self._go(t, State.RETRACT, self.abort_reason)

    def fault(self, t: float, cause: str) -> None:
        """An external fault (an exception in the loop, a device error) named by ``cause``:
        stop now."""
        if self.state is not State.FAULT:
            self.abort_reason = Reason(Cause.EXTERNAL, text=cause)
            self._go(t, State.FAULT, self.abort_reason)

    def reset(self, t: float) -> None:
        """Acknowledge a fault or a finished run: back to idle."""
        if self.state in (State.FAULT, State.DONE):
            self._go(t, State.IDLE, Reason(Cause.OPERATOR_RESET))
            self.abort_reason = None

    # --- per tick -------------------------------------------------------------------------

    def step(self, obs: Observation) -> Command:
        """Advance on one observation; returns this tick's :class:`Command`."""
        c, t = self.config, obs.t
        stale = _stale(obs, c.stale_time)
        faulty = None if obs.solver_ok else Cause.SOLVER_FAULT
        if faulty is None and not obs.joints_ok:
            faulty = Cause.JOINT_LIMIT
        s = self.state
        if s in ACTIVE:
            if stale:
                ages = (obs.tool_age, obs.patient_age)
                self._enter_hold(t, s, Reason(Cause.STALE_TRACKING, ages=ages), stale=True)
            elif faulty:
                self._enter_hold(t, s, Reason(faulty), stale=False)
            else:
                self._progress(obs)
        elif s is State.HOLD:
            self._in_hold(obs, stale, faulty)
        elif s is State.RETRACT:
            if faulty and self._persist("_fault_since", t, c.fault_after):
                self._go(t, State.FAULT, Reason(faulty, during=State.RETRACT))
            elif not faulty:
                self._fault_since = None
                if obs.depth <= -c.standoff + c.retract_tol:
                    self._go(t, State.DONE, Reason(Cause.RETRACTED))
        return self.command()

    def command(self) -> Command:
        """The command for the current state."""
        s = self.state
        return Command(
            state=s,
            hold=s in (State.HOLD, State.FAULT, State.IDLE, State.DONE),
            feed=s is State.DRILL,
            retract=s is State.RETRACT,
        )

    # --- internals ---------------------------------------------------------------------

    def _progress(self, obs: Observation) -> None:
        c, t, s = self.config, obs.t, self.state
        if s is State.APPROACH:
            if (
                obs.lateral <= c.approach_lateral
                and obs.angle <= c.approach_angle
                and abs(obs.depth + c.standoff) <= c.approach_depth
            ):
                self._go(t, State.ALIGN, Reason(Cause.AT_PRE_ENTRY))
        elif s is State.ALIGN:
            if obs.lateral <= c.align_lateral and obs.angle <= c.align_angle:
                if self._aligned_since is None:
                    self._aligned_since = t
                if t - self._aligned_since >= c.settle_time:
                    self._go(t, State.DRILL, Reason(Cause.ALIGNED))
            else:
                self._aligned_since = None
        elif s in (State.DRILL, State.DWELL):
            if obs.depth > c.planned_depth + c.max_overshoot:
                self._retract(t, Reason(Cause.DEPTH_BEYOND_PLAN, obs.depth))
            elif obs.lateral > c.max_lateral:
                self._retract(t, Reason(Cause.LATERAL_DEVIATION, obs.lateral))
            elif obs.angle > c.max_angle:
                self._retract(t, Reason(Cause.ANGLE_DEVIATION, obs.angle))
            elif s is State.DRILL:
                if obs.depth >= c.planned_depth - c.depth_margin - c.depth_tol or obs.feed_done:
                    self._go(t, State.DWELL, Reason(Cause.PLANNED_DEPTH))
            elif t - self._since >= c.dwell_time:
                self._go(t, State.RETRACT, Reason(Cause.DWELL_COMPLETE))

    def _enter_hold(self, t: float, s: State, reason: Reason, stale: bool) -> None:
        self.resume_state = s
        self.hold_reason = reason
        self._stale_since = t if stale else None
        self._fault_since = None if stale else t
        self._ok_since = None
        self._go(t, State.HOLD, reason)

    def _in_hold(self, obs: Observation, stale: bool, faulty: Cause | None) -> None:
        c, t = self.config, obs.t
        if stale:
            self._ok_since = None
            if self._stale_since is None:
                self._stale_since = t
            if t - self._stale_since >= c.retract_after:
                self._retract(t, Reason(Cause.TRACKING_LOST, t - self._stale_since))
                return
        else:
            self._stale_since = None
        if faulty:
            self._ok_since = None
            if self._fault_since is None:
                self._fault_since = t
            if t - self._fault_since >= c.fault_after:
                self._go(t, State.FAULT, Reason(faulty, t - self._fault_since))
                return
        else:
            self._fault_since = None
        if not stale and not faulty:
            if self._ok_since is None:
                self._ok_since = t
            if t - self._ok_since >= c.resume_time and self.resume_state is not None:
                self._go(t, self.resume_state, Reason(Cause.RESUME, after=self.hold_reason))

    def _retract(self, t: float, reason: Reason) -> None:
        self.abort_reason = reason
        self._go(t, State.RETRACT, reason)

    def _persist(self, attr: str, t: float, duration: float) -> bool:
        since = getattr(self, attr)
        if since is None:
            setattr(self, attr, t)
            return duration <= 0
        return t - since >= duration

    def _go(self, t: float, to: State, reason: Reason) -> None:
        tr = Transition(float(t), self.state, to, reason)
        self.transitions.append(tr)
        log.info("supervisor t=%.3f s: %s -> %s (%s)", t, tr.from_state.value, to.value, tr.cause)
        self.state = to
        self._since = t
        self._aligned_since = None
        if to is not State.HOLD:
            self._stale_since = None
            self._ok_since = None
            self._fault_since = None


def _stale(obs: Observation, limit: float) -> bool:
    return not (obs.tool_age <= limit and obs.patient_age <= limit)  # NaN counts as stale
