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
  marker's pose older than ``stale_time``, default 58.3 ms: the design tracker's latency, two
  frame periods and a 5 ms margin — the very tick it happens),
  on a solver fault, a joint-limit fault or the singularity guard holding the arm
  (:attr:`Cause.SINGULARITY`).  Resumes the interrupted state once everything is
  fresh/ok again for ``resume_time`` — tracking *settled* as well (``Observation.settled``:
  after it was untrusted, several consistent frames; unsettled counts as stale) — and, when
  the hold interrupted drill / dwell with the bur in bone (the estimated depth past
  ``−surface_margin``: the served depth's error bound), only if the tracked
  axis agrees with the drill's current axis (the tip within ``resume_lateral`` of it, the
  drill within ``resume_angle``): otherwise → *retract* (:attr:`Cause.AXIS_MISMATCH`), along
  the drill's own axis, never steering sideways in bone; retracts if tracking stays lost (or
  unsettled) for ``retract_after``; a solver/joint fault lasting ``fault_after`` ends in
  *fault*.
- **fault**: terminal stop (zero velocity) until :meth:`Supervisor.reset`.
- an independent **monitor** fault (``Observation.monitor_ok`` False: a camera bump, the
  tracked tip off the kinematic tip) holds from approach/align/drill/dwell the tick it is
  seen, and the hold neither resumes nor faults while it lasts: a latched monitor (the camera
  moved) keeps the arm still until it is cleared (re-registration).  With the bur in bone (the
  hold interrupted drill / dwell and the depth is past ``−surface_margin``) a monitor failing
  for ``monitor_retract_after`` retracts (:attr:`Cause.MONITOR`), an operator hold or not:
  the retract runs on the arm's own kinematics along the drill's axis frozen in ``base``, so
  it needs no camera.  Out of bone the hold lasts until the monitor clears.
- the **force/torque sensor** (``Observation.force_ok`` False: the axial force beyond its
  limit, its rate showing bone advancing onto the bur, a lateral force — a collision):
  from *drill* / *dwell*, or a hold that interrupted them, → *retract* the tick it is seen,
  whatever else holds (the bur leaves the bone along its axis); from *approach* / *align* (the
  bur in air) → *hold*, which resumes once the force is back within its limits.

During *drill* and *dwell*, a lateral deviation above ``max_lateral`` or an angle above
``max_angle`` → *retract*; an estimated depth beyond ``planned_depth + max_overshoot`` →
*retract* (the QP's hard depth stop should make that impossible; this is the second layer).

Every transition is recorded as a :class:`Transition` (time, from, to, :class:`Reason`) and
logged.  A :class:`Reason` carries its :class:`Cause` and the figures that triggered it as
fields; its :attr:`Reason.message` (the logged and reported text) is composed from them, so
callers decide on ``reason.cause`` (e.g. :attr:`Cause.retryable`), never on the text.
The vocabulary (states, observations, commands, causes, settings) is
:mod:`robot.supervisor_types`, re-exported here.  The supervisor only decides; the runner maps :class:`Command` to controller references
(pre-entry depth, feed, hold) — so it is testable alone with synthetic :class:`Observation` s.
Units: s, m, rad.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from planning.errors import ProcedureOrderError
from robot.supervisor_types import (
    ACTIVE,
    Cause,
    Command,
    Observation,
    Reason,
    State,
    SupervisorConfig,
    SupervisorLimits,
    Transition,
)

log = logging.getLogger(__name__)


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
    _monitor_since: float | None = None  # a monitor failing in a hold since
    #: An operator hold is latched (:meth:`hold`) until :meth:`release`.
    operator_hold: bool = False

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

    def hold(self, t: float) -> None:
        """The operator's hold: from a working state (or a hold), stop and stay — no resume,
        retract or fault on a timer — until :meth:`release`.  The force check still retracts
        a bur in bone, and so does a monitor failing for ``monitor_retract_after``."""
        if self.state not in ACTIVE and self.state is not State.HOLD:
            raise ProcedureOrderError(
                field="supervisor.hold", value=self.state.value,
                expected="approach, align, drill, dwell or hold",
            )  # fmt: skip
        self.operator_hold = True
        if self.state is not State.HOLD:
            self._enter_hold(t, self.state, Reason(Cause.OPERATOR_HOLD), stale=False)
            self._fault_since = None

    def release(self, t: float) -> None:
        """End the operator's hold: the hold resumes as any hold does (tracking fresh, the
        monitors and the solver well for the resume time)."""
        self.operator_hold = False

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
        unsettled = not obs.settled
        faulty = None if obs.solver_ok else Cause.SOLVER_FAULT
        if faulty is None and not obs.joints_ok:
            faulty = Cause.JOINT_LIMIT
        if faulty is None and not obs.dexterity_ok:
            faulty = Cause.SINGULARITY
        s = self.state
        in_bone = s in (State.DRILL, State.DWELL)
        if not obs.force_ok and (
            in_bone or (s is State.HOLD and self.resume_state in (State.DRILL, State.DWELL))
        ):
            self._retract(t, Reason(Cause.FORCE, text=obs.force_text))
        elif s in ACTIVE:
            if not obs.monitor_ok:
                self._enter_hold(t, s, Reason(Cause.MONITOR, text=obs.monitor_text), stale=False)
                self._fault_since = None
            elif not obs.force_ok:  # in air (approach / align): a collision holds
                self._enter_hold(t, s, Reason(Cause.FORCE, text=obs.force_text), stale=False)
                self._fault_since = None
            elif stale:
                ages = (obs.tool_age, obs.patient_age)
                self._enter_hold(t, s, Reason(Cause.STALE_TRACKING, ages=ages), stale=True)
            elif unsettled:
                self._enter_hold(t, s, Reason(Cause.UNSETTLED), stale=True)
            elif faulty:
                self._enter_hold(t, s, Reason(faulty), stale=False)
            else:
                self._progress(obs)
        elif s is State.HOLD:
            self._in_hold(obs, stale or unsettled, faulty)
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
        self._monitor_since = t if reason.cause is Cause.MONITOR else None
        self._go(t, State.HOLD, reason)

    def _bur_in_bone(self, depth: float) -> bool:
        """The hold interrupted drill / dwell and the bur may be in bone (NaN: in bone)."""
        in_hole = self.resume_state in (State.DRILL, State.DWELL)
        return in_hole and not depth <= -self.config.surface_margin

    def _in_hold(self, obs: Observation, stale: bool, faulty: Cause | None) -> None:
        c, t = self.config, obs.t
        if obs.monitor_ok:
            self._monitor_since = None
        else:  # a monitor failing with the bur in bone: out after monitor_retract_after
            if self._monitor_since is None:
                self._monitor_since = t
            lasted = t - self._monitor_since
            if lasted >= c.monitor_retract_after and self._bur_in_bone(obs.depth):
                self._retract(t, Reason(Cause.MONITOR, lasted, text=obs.monitor_text))
                return
        if self.operator_hold or not (obs.monitor_ok and obs.force_ok):  # nothing until cleared
            self._ok_since = self._stale_since = self._fault_since = None
            return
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
                in_bone = self._bur_in_bone(obs.depth)
                if in_bone and (obs.lateral > c.resume_lateral or obs.angle > c.resume_angle):
                    # the tracked axis disagrees with the drill's own: no steering in bone
                    self._retract(t, Reason(Cause.AXIS_MISMATCH, obs.lateral, angle=obs.angle))
                    return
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
            self._monitor_since = None
            self._stale_since = None
            self._ok_since = None
            self._fault_since = None
            self.operator_hold = False


def _stale(obs: Observation, limit: float) -> bool:
    return not (obs.tool_age <= limit and obs.patient_age <= limit)  # NaN counts as stale


__all__ = [
    "ACTIVE",
    "Cause",
    "Command",
    "Observation",
    "Reason",
    "State",
    "Supervisor",
    "SupervisorConfig",
    "SupervisorLimits",
    "Transition",
]
