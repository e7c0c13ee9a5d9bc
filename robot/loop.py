"""The per-tick drilling loop: axis source → supervisor → references → QP → backend.

One :meth:`DrillLoop.tick` (every ``dt``, 1 kHz):

1. read the joints from the :class:`~robot.backend.RobotBackend`; one Pinocchio pass;
2. ask the :class:`AxisSource` for the planned axis in ``base`` and the tracking ages — the
   ground truth (:class:`robot.sim.ground_truth_axis.GroundTruthAxis`, for controller tests) or the tracker in the loop
   (:class:`robot.tracked_axis.TrackedAxis`: the tracked chain, paper eq. 1, mapped into
   ``base`` through the hand-eye calibration, with the markers' ages and the patient's
   velocity).  While tracking is stale the last good axis is kept (frozen in ``base``); once
   it was untrusted (stale, or a monitor failing) it is trusted again only when the source
   reports ``settle_frames`` consistent frames (``AxisEstimate.settled_frames``): until then
   the axis stays frozen, a hold stays in base and the supervisor sees tracking unsettled;
3. lateral / angle / depth of the tip against that axis — the depth a reaction time
   (``depth_lead_time``) ahead when the patient moves along the axis onto the bur (the
   tracked velocity × that time: the depth stop and the supervisor stop that much earlier) —
   and the flange's force/torque verdict (:class:`robot.force_monitor.ForceMonitor`, tared
   at the start and when the aligned bur starts drilling, in air and at rest) → the
   :class:`~robot.supervisor.Supervisor`;
4. references by state: approach → the online ruckig approach's virtual path frame
   (:class:`~robot.feed.TaskSpaceApproach`, re-targeted on the moving axis every tick) at
   depth ``−standoff``; align → the axis itself; drill → the :class:`FeedProfile` (ruckig by
   default) from the current depth to the depth stop, paused (depth held, the tip following
   the patient: a hold relative to the patient) while the axis source reports an abrupt
   patient motion or an overdue frame (a frame missed or late: the feed stops at the first
   missed frame, a frame before the stale hold; each pause's start in :attr:`pause_log`);
   dwell → hold the depth; retract → straight out along the drill's axis as it was at the
   onset (:class:`robot.safe_motion.RetractAxis`: fixed to the patient while tracking is
   fresh, frozen in ``base`` otherwise and after an axis mismatch at resume) by the onset
   depth plus ``standoff``, after a force fault or during a jerk at the fast escape profile
   (:func:`robot.escape.escapes`); hold →
   zero velocity relative to the patient where tracking allows, in base otherwise
   (:mod:`robot.hold_targets`); fault / idle / done and a plain hold in base → an
   acceleration-limited stop (:func:`robot.safe_motion.stop_velocity`);
5. with a :class:`~robot.lateral_admittance.LateralAdmittance` (``admittance``), in bone: the
   flange's lateral force above its deadband moves the bur sideways with the wall; its
   offset is added to every target and holds and retracts are anchored at the tip less it
   (:class:`robot.hold_targets.HoldTargets`); an offset the tracker never confirms latches
   the admittance, which the supervisor sees as a force fault (a retract);
6. one QP solve — also while holding, so that a transient solver failure clears and the
   supervisor resumes; its ``dq`` (or the stop's) to the backend; step.

Every fault ends in hold or retract: a failed solve holds (the supervisor then faults if it
lasts), and any exception raised inside a tick (axis source, references, supervisor) is caught,
the arm is stopped within its acceleration limits and the supervisor goes to ``fault``.
A retry after a retraction is never automatic: :meth:`DrillLoop.acknowledge_retry` (the
operator's acknowledgement) restarts, and refuses while tracking is stale; a restart with the
bur in bone raises (the approach would move it freely there).

Seams: :class:`AxisSource` (ground truth, tracker), :class:`FeedProfile` (ruckig, linear),
:class:`~robot.backend.RobotBackend` (PyBullet, a real arm).  Units: m, rad, s.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from typing import NamedTuple

import numpy as np

from planning.errors import InputError, ProcedureOrderError
from planning.se3 import Array
from planning.trajectory import FeedLimits
from robot.axis_settle import TrustGate
from robot.axis_source import AxisEstimate, AxisSource
from robot.backend import JointState, RobotBackend
from robot.controller import DrillQP
from robot.escape import ESCAPE, escapes
from robot.feed import FeedProfile, LinearFeed, RuckigFeed, TaskSpaceApproach
from robot.force_monitor import ForceMonitor
from robot.hold_targets import HoldTargets
from robot.lateral_admittance import LateralAdmittance
from robot.model import RobotModel
from robot.safe_motion import RetractAxis, stop_velocity
from robot.supervisor import Cause, Observation, State, Supervisor
from robot.target import PathTarget
from robot.tasks.lateral import LateralTask

log = logging.getLogger(__name__)

__all__ = [
    "AxisEstimate",
    "AxisSource",
    "DrillLoop",
    "FeedProfile",
    "LinearFeed",
    "RuckigFeed",
    "TickLog",
]


class TickLog(NamedTuple):
    """One tick: time [s], state, lateral [m], angle [rad], depth [m] (estimates against the
    axis in use), the command [rad/s] and the controller's tick time [s] (0 when holding)."""

    t: float
    state: State
    lateral: float
    angle: float
    depth: float
    dq: Array
    tick_time: float


class DrillLoop:
    """See the module docstring.  ``standoff`` must match the supervisor's.

    The loop owns ``model``'s per-tick state: it alone calls ``model.update`` (once per
    tick, at the measured joints) and hands the model to the axis source's readers and the
    controller, which only read it.

    ``feed``: the drilling profile (default :class:`~robot.feed.RuckigFeed` with the default
    :class:`~planning.trajectory.FeedLimits`); ``retract``: the retraction profile (default a
    ruckig profile at ``retract_speed`` [m/s]); ``approach``: the online ruckig approach
    (:class:`~robot.feed.TaskSpaceApproach`; ``None`` = the QP tasks pull the tip onto the
    pre-entry pose directly).
    """

    def __init__(
        self,
        backend: RobotBackend,
        model: RobotModel,
        qp: DrillQP,
        supervisor: Supervisor,
        axis_source: AxisSource,
        feed: FeedProfile | None = None,
        retract_speed: float = 5e-3,
        *,
        retract: FeedProfile | None = None,
        approach: TaskSpaceApproach | None = None,
        force_monitor: ForceMonitor | None = None,
        escape: FeedProfile | None = None,
        depth_lead_time: float = 0.0,
        settle_frames: int = 6,
        admittance: LateralAdmittance | None = None,
    ) -> None:
        if not (math.isfinite(depth_lead_time) and 0.0 <= depth_lead_time <= 1.0):
            raise InputError(field="depth_lead_time", value=depth_lead_time, expected="0–1 s")
        self.trust = TrustGate(settle_frames)  # trusted, and settled after it was not
        self.settle_frames = settle_frames
        self.backend, self.model, self.qp = backend, model, qp
        self.supervisor, self.axis_source = supervisor, axis_source
        self.feed = feed or RuckigFeed()
        self.retract = retract or RuckigFeed(
            FeedLimits(retract_rate=retract_speed, retract_acceleration=10 * retract_speed,
                       retract_jerk=100 * retract_speed),
            "retract",
        )  # fmt: skip
        self.approach = approach
        self.force_monitor = force_monitor
        self.escape = escape or RuckigFeed(ESCAPE, "retract")
        self.depth_lead_time = float(depth_lead_time)
        self.depth_lead = 0.0  # the last tick's depth lead [m]
        self.standoff = supervisor.config.standoff
        self.planned_depth = qp.depth_stop.planned_depth
        self.axis = PathTarget()  # the (estimated) planned axis the supervisor judges against
        self.retracting = RetractAxis()  # the axis a retract leaves along
        self._a_max = np.asarray(model.a_max, dtype=float)
        self._dq_cmd = np.zeros(model.nv)  # the last command [rad/s]
        self.fresh = False  # tracking was fresh at the last tick
        self._zero = np.zeros(model.nv)
        self._v0 = (0.0, 0.0, 0.0)
        self.faults: list[str] = []
        self.admittance = admittance
        lateral = next((tk for tk in qp.controller.tasks if isinstance(tk, LateralTask)), None)
        #: the hold targets and the admittance's offset on every target
        self.holds = HoldTargets(qp.target, model, admittance, lateral)
        self.in_bone = False  # the tip below the estimated surface (the admittance's gate)
        self.pauses = 0  # feed pauses (patient motion, a missed or late frame)
        self.pause_log: list[float] = []  # the time [s] each pause started
        self._reset_phase()

    def _reset_phase(self) -> None:
        self._phase: State | None = None
        self._d_ref = -self.standoff
        self._solver_ok = True
        self._steered = True  # the last tick's command was the QP's
        self._feed_done = False
        self._have_axis = False
        self._paused = False
        self._vw: tuple = (self._v0, self._v0)
        self.retracting.reset()
        self._profile: FeedProfile = self.retract  # the retract's profile (escape on a force)
        self._rate = 0.0  # the last depth reference rate [m/s]
        self.holds.reset()

    @property
    def follow_ticks(self) -> int:
        """Hold ticks spent following the patient (:class:`~robot.hold_targets.HoldTargets`)."""
        return self.holds.follow_ticks

    def set_depth_margin(self, margin: float) -> None:
        """Stop ``margin`` [m] short of the planned depth, in the QP's depth stop and the
        supervisor's completion test alike (they must agree).  Set it before drilling, e.g.
        from the served depth's predicted σ (:func:`robot.served_uncertainty.depth_margin`).

        Raises:
            InputError: ``margin`` not finite, negative, or not below the planned depth.
        """
        m = float(margin)
        if not (math.isfinite(m) and 0.0 <= m < self.planned_depth):
            raise InputError(
                field="depth_margin",
                value=margin,
                expected=f"0 ≤ margin < planned depth ({self.planned_depth:g} m)",
            )
        self.qp.depth_stop.margin = m
        sup = self.supervisor
        sup.config = dataclasses.replace(sup.config, depth_margin=m)

    def bur_in_bone(self) -> bool:
        """The tip below ``−surface_margin`` of the (last) planned axis's surface, as the
        model's tip and that axis give it (a NaN depth counts as in bone)."""
        depth = self.axis.deviations(self.model.p_tip, self.model.R_tip[:, 2])[2]
        return not depth <= -self.supervisor.config.surface_margin

    def acknowledge_retry(self, t: float) -> bool:
        """The operator's acknowledgement of a retry after a retraction: restart (see
        :meth:`restart`) if the procedure ended (done), tracking is fresh now and the bur is
        out of bone; else refuse.

        Returns:
            True when the procedure restarted.
        """
        if self.supervisor.state is not State.DONE or not self.fresh or self.bur_in_bone():
            return False
        self.restart(t)
        return True

    def restart(self, t: float) -> None:
        """Start the procedure again after it ended (done / fault acknowledged): approach,
        align and drill on — the feed resumes from wherever the tip is (a retry after an
        abort).  Never from inside bone: the approach moves the tip freely (sideways, tilted)
        onto the pre-entry pose.

        Raises:
            ProcedureOrderError: the bur is in bone (abort first: the retract leaves along
                the drill's axis).
        """
        if self._have_axis and self.bur_in_bone():
            depth = self.axis.deviations(self.model.p_tip, self.model.R_tip[:, 2])[2]
            raise ProcedureOrderError(
                field="restart",
                value=f"the tip {depth * 1e3:.2f} mm below the surface",
                expected="the bur out of bone (abort first: it retracts along the drill's axis)",
            )
        self.supervisor.reset(t)
        self._reset_phase()
        self.supervisor.start(t)

    def tick(self) -> TickLog:
        """One control period.  Never raises on controller, estimator or supervisor faults: a
        solver fault holds; any exception in the axis source, the references or the supervisor
        commands zero velocity, steps the backend and ends in ``fault`` (logged, and its text
        kept in :attr:`faults`)."""
        js = self.backend.read_joints()
        try:
            dq, log_ = self._tick(js)
        except Exception as exc:  # never an uncaught exception with the arm moving
            cause = f"loop exception: {type(exc).__name__}: {exc}"
            log.exception("drill loop tick failed -> hold")
            self.faults.append(cause)
            self.supervisor.fault(js.t, cause)
            dq = stop_velocity(self._dq_cmd, self._a_max, self.backend.dt)
            log_ = TickLog(js.t, self.supervisor.state, math.nan, math.nan, math.nan, dq, 0.0)
        self._dq_cmd[:] = dq
        self.backend.command_velocity(dq)
        self.backend.step()
        return log_

    def _tick(self, js: JointState) -> tuple[Array, TickLog]:
        t, q, sup, target, axis = js.t, js.q, self.supervisor, self.qp.target, self.axis
        model = self.model
        model.update(q)
        est = self.axis_source.estimate(t, q)
        stale_limit = sup.config.stale_time
        trusted = est.tool_age <= stale_limit and est.patient_age <= stale_limit
        trusted = trusted and est.monitors_ok  # a failing monitor: the axis is not trusted
        fresh, settled = self.trust.update(trusted, est.settled_frames)
        self.fresh = fresh
        if fresh or not self._have_axis:
            v = self._v0 if est.velocity is None else tuple(est.velocity.tolist())
            w = self._v0 if est.angular_velocity is None else tuple(est.angular_velocity.tolist())
            axis.set(est.T_base_path, velocity=v, angular_velocity=w, validate=False)
            self._vw = (v, w)
            self._have_axis = True
            depth_est = est.depth_estimate
        else:  # stale: keep the axis frozen in base, no feed-forward, FK depth
            self._vw = (self._v0, self._v0)
            axis.set(velocity=self._v0, angular_velocity=self._v0)
            depth_est = None
        lateral, angle, depth = axis.deviations(model.p_tip, model.R_tip[:, 2])
        if depth_est is not None:
            depth = depth_est
        depth_now = depth  # the depth without the lead (the admittance's in-bone gate)
        self.depth_lead = 0.0
        if fresh and self.depth_lead_time > 0.0:
            # the patient's velocity along the axis under the tip (> 0: bone coming onto the
            # bur): the depth stop and the supervisor see the depth a reaction time ahead
            vx, vy, vz = axis.point_velocity(model.p_tip)
            zx, zy, zz = axis.z_f
            self.depth_lead = max(0.0, -(zx * vx + zy * vy + zz * vz)) * self.depth_lead_time
            if self.depth_lead > 0.0:
                depth = depth_est = depth + self.depth_lead
        force_ok, force_text = True, None
        fm = self.force_monitor
        if fm is not None:
            if not fm.tared:  # zero the sensor at the start (the arm at rest, the bur in air)
                fm.tare()
            R_base_flange = model.placement(model.flange_frame)[:3, :3]
            z_sensor = R_base_flange.T @ model.R_tip[:, 2]
            fm.update(t, z_sensor)
            force_ok, force_text = fm.cause is None, fm.verdict
        if sup.state is State.RETRACT and self.retracting.depth0 is not None:
            # judged along the retract's own axis: onset depth + travel along it
            lateral, angle, depth = self.retracting.deviations(model.p_tip, model.R_tip[:, 2])
            depth_est, depth_now = None, depth
        adm = self.admittance
        if adm is not None:  # the bur yields sideways to the wall's force (in bone)
            self.in_bone = depth_now > -adm.params.surface_margin
            F = np.zeros(3)
            if fm is not None and fm.tared:
                F = R_base_flange @ fm.lateral_vector
            # anti-windup: while the arm is stopped (a plain stop, a failed solve) the bur
            # does not follow the offset, so it must not grow (a resume would jump by it)
            z_tip, dt = model.R_tip[:, 2], self.backend.dt
            adm.update(F, z_tip, self.in_bone, dt, self._steered, max(depth_now, 0.0))
            text = adm.fault or adm.alarm  # unconfirmed sideways, or the bone felt moving
            if text is not None and force_ok:
                force_ok, force_text = False, text
        cmd = sup.step(
            Observation(
                t,
                est.tool_age,
                est.patient_age,
                lateral,
                angle,
                depth,
                solver_ok=self._solver_ok,
                joints_ok=float(model.limit_distance.min()) >= -1e-3,
                feed_done=self._feed_done,
                monitor_ok=est.monitors_ok,
                monitor_text=est.monitor_text,
                force_ok=force_ok,
                force_text=force_text,
                settled=settled,
                dexterity_ok=self.qp.guard is None or not self.qp.guard.holding,
            )
        )
        state = cmd.state
        if fm is not None and state is State.DRILL and self._phase is State.ALIGN:
            fm.tare()  # aligned above the entry, at rest, the bur in air: zero it again
        v, w = self._vw
        if state is State.RETRACT and self._phase is not State.RETRACT:
            reason = sup.abort_reason
            # an axis that disagrees with the drill's at resume is not trusted to move it
            mismatch = reason is not None and reason.cause is Cause.AXIS_MISMATCH
            # the hole's axis at the tip: the tip less the admittance's offset (re-added)
            self.retracting.start(self.holds.anchor(), axis, depth, not fresh or mismatch)
            jerking = est.moving or (adm is not None and adm.active)  # the bone moving
            self._profile = self.escape if escapes(reason, jerking) else self.retract
        if state is State.RETRACT:  # the onset's drill axis (safe_motion.RetractAxis)
            rt = self.retracting.update(axis, fresh)
            target.set(rt.T_base_path, velocity=rt.v_f, angular_velocity=rt.w_f, validate=False)
            depth_est = None  # the depth stop on the retract axis: forward kinematics
        elif state is State.APPROACH and self.approach is not None:
            if self._phase is not State.APPROACH or not self.approach.active:
                self.approach.start(model.T_base_tip, model.J_lin @ js.dq, axis.T_base_path)
            T_v, v_v, w_v, _ = self.approach.step(axis.T_base_path, np.asarray(v), np.asarray(w))
            target.set(T_v, velocity=v_v, angular_velocity=w_v, validate=False)
        else:
            if self.approach is not None:
                self.approach.active = False
            target.set(axis.T_base_path, velocity=v, angular_velocity=w, validate=False)
        self._references(t, state, depth, depth_est, est.moving or est.overdue)
        holds, reason = self.holds, sup.hold_reason
        follow = holds.follow(state, fresh, self._solver_ok, reason, axis, depth)
        in_base = holds.hold_base(state, follow, self.in_bone, reason, depth)
        holds.apply_offset(state)
        steered = False  # this tick's command is the QP's (its target carries the offset)
        if cmd.hold:
            dq, tick_time = stop_velocity(self._dq_cmd, self._a_max, self.backend.dt), 0.0
            if state is State.HOLD:  # keep solving: the solver flag must be able to clear
                res = self.qp.controller.solve(model, self._dq_cmd)
                self._solver_ok, tick_time = res.ok, res.tick_time
                if follow and res.ok:  # zero velocity relative to the patient
                    dq, steered = res.dq, True
                    holds.follow_ticks += 1
                elif in_base and res.ok:  # held in base, yielding to the wall
                    dq, steered = res.dq, True
        else:
            # the acceleration limits act on the command sequence (the drive's setpoint)
            res = self.qp.controller.solve(model, self._dq_cmd)
            self._solver_ok = res.ok
            dq, tick_time, steered = res.dq, res.tick_time, res.ok
            if not res.ok:  # a failed solve: stop within the acceleration limits
                dq = stop_velocity(self._dq_cmd, self._a_max, self.backend.dt)
        self._steered = steered
        return dq, TickLog(t, state, lateral, angle, depth, dq, tick_time)

    def run(self, seconds: float, until_done: bool = True) -> list[TickLog]:
        """Tick for ``seconds`` [s] of backend time (or until done / fault)."""
        logs = []
        for _ in range(round(seconds / self.backend.dt)):
            logs.append(self.tick())
            if until_done and self.supervisor.state in (State.DONE, State.FAULT):
                break
        return logs

    def _references(
        self, t: float, state: State, depth: float, depth_est: float | None, moving: bool = False
    ) -> None:
        target = self.qp.target
        if state is State.DRILL and state is self._phase and moving != self._paused:
            self._paused = moving
            if not moving:  # the patient settled: feed on from the held reference
                self.feed.start(t, self._d_ref, self.qp.depth_stop.max_depth)
            else:
                self.pauses += 1
                self.pause_log.append(t)
        if state is not self._phase:  # entering a state: (re)plan its reference
            if state is State.DRILL:
                self.feed.start(t, max(depth, self._d_ref), self.qp.depth_stop.max_depth)
                self._feed_done = False
                self._paused = False
            elif state is State.RETRACT:  # along the retract axis: from 0 to onset + standoff
                d0 = self.retracting.depth0 or 0.0
                v0 = max(self._rate, 0.0) if self._profile is self.escape else 0.0
                self._profile.start(t, 0.0, min(0.0, -(d0 + self.standoff)), v0)
            self._phase = state
        rate = 0.0
        if state in (State.APPROACH, State.ALIGN):
            self._d_ref = -self.standoff
        elif state is State.DRILL and not self._paused:
            self._d_ref, rate, self._feed_done = self.feed.sample(t)
        elif state is State.RETRACT:
            self._d_ref, rate, _ = self._profile.sample(t)
        self._rate = rate
        target.set(depth_ref=self._d_ref, depth_rate=rate, depth_estimate=depth_est)
