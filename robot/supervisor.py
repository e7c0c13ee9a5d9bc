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

Every transition is recorded as a :class:`Transition` (time, from, to, cause) and logged.
The supervisor only decides; the runner maps :class:`Command` to controller references
(pre-entry depth, feed, hold) — so it is testable alone with synthetic :class:`Observation` s.
Units: s, m, rad.
"""

from __future__ import annotations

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


@dataclass(frozen=True)
class Transition:
    t: float
    from_state: State
    to_state: State
    cause: str


@dataclass(frozen=True)
class SupervisorConfig:
    """Thresholds [s, m, rad].  ``planned_depth`` and ``depth_margin`` must match the
    controller's depth stop."""

    planned_depth: float
    depth_margin: float = 2e-4
    standoff: float = 5e-3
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
        for name, value in self.__dict__.items():
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise InputError(
                    field=f"SupervisorConfig.{name}", value=value, expected="a finite value ≥ 0"
                )
        if self.planned_depth <= self.depth_margin:
            raise InputError(
                field="SupervisorConfig.planned_depth",
                value=self.planned_depth,
                expected=f"> depth_margin ({self.depth_margin:g} m)",
            )
        if self.stale_time <= 0:
            raise InputError(field="SupervisorConfig.stale_time", value=0, expected="> 0 s")


@dataclass
class Supervisor:
    """The state machine (see the module docstring)."""

    config: SupervisorConfig
    state: State = State.IDLE
    transitions: list[Transition] = field(default_factory=list)
    resume_state: State | None = None
    hold_cause: str | None = None
    abort_cause: str | None = None
    _since: float = 0.0  # time the current state was entered
    _stale_since: float | None = None
    _fault_since: float | None = None
    _ok_since: float | None = None
    _aligned_since: float | None = None

    # --- operator commands -------------------------------------------------------------

    def start(self, t: float) -> None:
        """Begin the procedure (idle → approach)."""
        if self.state is not State.IDLE:
            raise ProcedureOrderError(
                field="supervisor.start", value=self.state.value, expected="state idle"
            )
        self._go(t, State.APPROACH, "operator start")

    def abort(self, t: float, cause: str = "operator abort") -> None:
        """Retract now (from any working state or hold)."""
        if self.state in ACTIVE or self.state is State.HOLD:
            self.abort_cause = cause
            self._go(t, State.RETRACT, cause)

    def fault(self, t: float, cause: str) -> None:
        """An external fault (an exception in the loop, a device error): stop now."""
        if self.state is not State.FAULT:
            self.abort_cause = cause
            self._go(t, State.FAULT, cause)

    def reset(self, t: float) -> None:
        """Acknowledge a fault or a finished run: back to idle."""
        if self.state in (State.FAULT, State.DONE):
            self._go(t, State.IDLE, "operator reset")
            self.abort_cause = None

    # --- per tick -------------------------------------------------------------------------

    def step(self, obs: Observation) -> Command:
        """Advance on one observation; returns this tick's :class:`Command`."""
        c, t = self.config, obs.t
        stale = _stale(obs, c.stale_time)
        faulty = None if obs.solver_ok else "solver fault"
        if faulty is None and not obs.joints_ok:
            faulty = "joint limit"
        s = self.state
        if s in ACTIVE:
            if stale:
                self._enter_hold(t, s, f"stale tracking ({_stale_text(obs)})", stale=True)
            elif faulty:
                self._enter_hold(t, s, faulty, stale=False)
            else:
                self._progress(obs)
        elif s is State.HOLD:
            self._in_hold(obs, stale, faulty)
        elif s is State.RETRACT:
            if faulty and self._persist("_fault_since", t, c.fault_after):
                self._go(t, State.FAULT, f"{faulty} during retract")
            elif not faulty:
                self._fault_since = None
                if obs.depth <= -c.standoff + c.retract_tol:
                    self._go(t, State.DONE, "retracted to standoff")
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
                self._go(t, State.ALIGN, "at pre-entry pose")
        elif s is State.ALIGN:
            if obs.lateral <= c.align_lateral and obs.angle <= c.align_angle:
                if self._aligned_since is None:
                    self._aligned_since = t
                if t - self._aligned_since >= c.settle_time:
                    self._go(t, State.DRILL, "aligned")
            else:
                self._aligned_since = None
        elif s in (State.DRILL, State.DWELL):
            if obs.depth > c.planned_depth + c.max_overshoot:
                self._retract(t, f"depth stop: depth {obs.depth * 1e3:.3f} mm beyond plan")
            elif obs.lateral > c.max_lateral:
                self._retract(t, f"lateral deviation {obs.lateral * 1e3:.3f} mm")
            elif obs.angle > c.max_angle:
                self._retract(t, f"angle deviation {math.degrees(obs.angle):.2f} deg")
            elif s is State.DRILL:
                if obs.depth >= c.planned_depth - c.depth_margin - c.depth_tol or obs.feed_done:
                    self._go(t, State.DWELL, "planned depth reached")
            elif t - self._since >= c.dwell_time:
                self._go(t, State.RETRACT, "dwell complete")

    def _enter_hold(self, t: float, s: State, cause: str, stale: bool) -> None:
        self.resume_state = s
        self.hold_cause = cause
        self._stale_since = t if stale else None
        self._fault_since = None if stale else t
        self._ok_since = None
        self._go(t, State.HOLD, cause)

    def _in_hold(self, obs: Observation, stale: bool, faulty: str | None) -> None:
        c, t = self.config, obs.t
        if stale:
            self._ok_since = None
            if self._stale_since is None:
                self._stale_since = t
            if t - self._stale_since >= c.retract_after:
                self._retract(t, f"tracking lost for {t - self._stale_since:.3f} s")
                return
        else:
            self._stale_since = None
        if faulty:
            self._ok_since = None
            if self._fault_since is None:
                self._fault_since = t
            if t - self._fault_since >= c.fault_after:
                self._go(t, State.FAULT, f"{faulty} for {t - self._fault_since:.3f} s")
                return
        else:
            self._fault_since = None
        if not stale and not faulty:
            if self._ok_since is None:
                self._ok_since = t
            if t - self._ok_since >= c.resume_time and self.resume_state is not None:
                self._go(t, self.resume_state, f"resume after {self.hold_cause}")

    def _retract(self, t: float, cause: str) -> None:
        self.abort_cause = cause
        self._go(t, State.RETRACT, cause)

    def _persist(self, attr: str, t: float, duration: float) -> bool:
        since = getattr(self, attr)
        if since is None:
            setattr(self, attr, t)
            return duration <= 0
        return t - since >= duration

    def _go(self, t: float, to: State, cause: str) -> None:
        tr = Transition(float(t), self.state, to, cause)
        self.transitions.append(tr)
        log.info("supervisor t=%.3f s: %s -> %s (%s)", t, tr.from_state.value, to.value, cause)
        self.state = to
        self._since = t
        self._aligned_since = None
        if to is not State.HOLD:
            self._stale_since = None
            self._ok_since = None
            self._fault_since = None


def _stale(obs: Observation, limit: float) -> bool:
    return not (obs.tool_age <= limit and obs.patient_age <= limit)  # NaN counts as stale


def _stale_text(obs: Observation) -> str:
    return f"tool {obs.tool_age * 1e3:.0f} ms, patient {obs.patient_age * 1e3:.0f} ms"
