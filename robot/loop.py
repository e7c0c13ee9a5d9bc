"""The per-tick drilling loop: axis source → supervisor → references → QP → backend.

One :meth:`DrillLoop.tick` (every ``dt``, 1 kHz):

1. read the joints from the :class:`~robot.backend.RobotBackend`;
2. ask the :class:`AxisSource` for the planned axis in ``base`` and the tracking ages (the
   ground truth in this round; in the closed loop the tracked chain — paper eq. 1 — mapped
   into ``base`` by the hand-eye calibration, with the markers' ages and the patient's
   velocity).  While tracking is stale the last good axis is kept (frozen in ``base``);
3. one Pinocchio pass; lateral / angle / depth of the tip against the axis → the
   :class:`~robot.supervisor.Supervisor`;
4. references by state: approach / align → depth ``−standoff``; drill → the
   :class:`FeedProfile` from the current depth to the planned depth; dwell → hold the depth;
   retract → back to ``−standoff`` at ``retract_speed``; hold / fault / idle / done → zero
   velocity without solving;
5. one QP solve; its ``dq`` (or zero) to the backend; step.

Seams: :class:`AxisSource` (ground truth, tracker), :class:`FeedProfile` (the linear ramp
here; ruckig from ``planning`` later), :class:`~robot.backend.RobotBackend` (PyBullet, a real
arm).  Units: m, rad, s.
"""

from __future__ import annotations

import abc
import math
from typing import NamedTuple

import numpy as np

from planning.errors import InputError
from planning.se3 import Array
from robot.backend import RobotBackend
from robot.controller import DrillQP
from robot.model import RobotModel
from robot.supervisor import Observation, State, Supervisor


class AxisEstimate(NamedTuple):
    """What the axis source knows at time ``t``.

    T_base_path: planned axis in ``base`` (4×4); tool_age / patient_age: age [s] of the latest
    usable pose of each marker; depth_estimate: tracked tip depth [m] for the depth stop
    (``None``: forward kinematics); velocity [m/s] / angular_velocity [rad/s]: motion of the
    path frame in ``base`` (feed-forward), or ``None``.
    """

    T_base_path: Array
    tool_age: float
    patient_age: float
    depth_estimate: float | None = None
    velocity: Array | None = None
    angular_velocity: Array | None = None


class AxisSource(abc.ABC):
    """Where the controller's planned axis comes from."""

    @abc.abstractmethod
    def estimate(self, t: float, q: Array) -> AxisEstimate:
        """The axis at time ``t`` [s] with the arm at ``q`` [rad]."""


class GroundTruthAxis(AxisSource):
    """The TRUE axis from the simulation: ``T_base_jaw(t) · T_jaw_path``, always fresh; with
    ``feedforward`` also its true velocity (central difference of the jaw motion over 1 ms,
    refreshed every 10 ms)."""

    def __init__(self, world, T_jaw_path: Array, feedforward: bool = True) -> None:
        self.world = world
        self.T_jaw_path = np.asarray(T_jaw_path, dtype=float)
        self.feedforward = feedforward
        self._t_ff = -math.inf
        self._vw: tuple[Array | None, Array | None] = (None, None)

    def estimate(self, t: float, q: Array) -> AxisEstimate:
        T = self.world.T_base_jaw @ self.T_jaw_path
        if not self.feedforward:
            return AxisEstimate(T, 0.0, 0.0)
        if t - self._t_ff < 0.01:  # the patient's velocity changes slowly: refresh at 100 Hz
            return AxisEstimate(T, 0.0, 0.0, None, *self._vw)
        self._t_ff = t
        h = 5e-4
        motion, T0 = self.world.jaw_motion, self.world.layout.T_base_jaw
        Ta = T0 @ motion.displacement(t - h) @ self.T_jaw_path
        Tb = T0 @ motion.displacement(t + h) @ self.T_jaw_path
        v = (Tb[:3, 3] - Ta[:3, 3]) / (2 * h)
        w = _log3(Tb[:3, :3] @ Ta[:3, :3].T) / (2 * h)
        self._vw = (v, w)
        return AxisEstimate(T, 0.0, 0.0, None, v, w)


def _log3(R: Array) -> Array:
    """Rotation vector of a (near-identity) rotation matrix [rad]."""
    c = max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0))
    th = math.acos(c)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return 0.5 * w if th < 1e-9 else w * (th / (2.0 * math.sin(th)))


class FeedProfile(abc.ABC):
    """A 1-D motion along the axis: ``start`` then ``sample``."""

    @abc.abstractmethod
    def start(self, t: float, d_from: float, d_to: float) -> None:
        """Plan from depth ``d_from`` to ``d_to`` [m] starting at ``t`` [s]."""

    @abc.abstractmethod
    def sample(self, t: float) -> tuple[float, float, bool]:
        """``(depth [m], rate [m/s], done)`` at ``t``."""


class LinearFeed(FeedProfile):
    """Constant-speed ramp (``speed`` [m/s]) — the placeholder for a ruckig profile."""

    def __init__(self, speed: float) -> None:
        if not (math.isfinite(speed) and speed > 0):
            raise InputError(field="feed speed", value=speed, expected="> 0 m/s")
        self.speed = float(speed)
        self._t0, self._d0, self._d1 = 0.0, 0.0, 0.0

    def start(self, t: float, d_from: float, d_to: float) -> None:
        self._t0, self._d0, self._d1 = t, d_from, d_to

    def sample(self, t: float) -> tuple[float, float, bool]:
        span = self._d1 - self._d0
        dur = abs(span) / self.speed
        if t - self._t0 >= dur:
            return self._d1, 0.0, True
        sign = 1.0 if span >= 0 else -1.0
        return self._d0 + sign * self.speed * (t - self._t0), sign * self.speed, False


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
    """See the module docstring.  ``standoff`` must match the supervisor's."""

    def __init__(
        self,
        backend: RobotBackend,
        model: RobotModel,
        qp: DrillQP,
        supervisor: Supervisor,
        axis_source: AxisSource,
        feed: FeedProfile | None = None,
        retract_speed: float = 5e-3,
    ) -> None:
        self.backend, self.model, self.qp = backend, model, qp
        self.supervisor, self.axis_source = supervisor, axis_source
        self.feed = feed or LinearFeed(1e-3)
        self.retract = LinearFeed(retract_speed)
        self.standoff = supervisor.config.standoff
        self.planned_depth = qp.depth_stop.planned_depth
        self._phase: State | None = None
        self._d_ref = -self.standoff
        self._solver_ok = True
        self._feed_done = False
        self._have_axis = False
        self._zero = np.zeros(model.nv)

    def tick(self) -> TickLog:
        """One control period (never raises on controller faults: they hold)."""
        js = self.backend.read_joints()
        t, sup, target = js.t, self.supervisor, self.qp.target
        est = self.axis_source.estimate(t, js.q)
        stale_limit = sup.config.stale_time
        fresh = est.tool_age <= stale_limit and est.patient_age <= stale_limit
        if fresh or not self._have_axis:
            target.set(
                est.T_base_path,
                depth_estimate=est.depth_estimate,
                velocity=est.velocity if est.velocity is not None else (0.0, 0.0, 0.0),
                angular_velocity=(
                    est.angular_velocity if est.angular_velocity is not None else (0.0, 0.0, 0.0)
                ),
                validate=False,
            )
            self._have_axis = True
        else:  # stale: keep the axis frozen in base, no feed-forward, FK depth
            target.set(velocity=(0.0, 0.0, 0.0), angular_velocity=(0.0, 0.0, 0.0))
        self.model.update(js.q)
        lateral, angle, depth = target.deviations(self.model.p_tip, self.model.R_tip[:, 2])
        if target.depth_estimate is not None:
            depth = target.depth_estimate
        cmd = sup.step(
            Observation(
                t,
                est.tool_age,
                est.patient_age,
                lateral,
                angle,
                depth,
                solver_ok=self._solver_ok,
                joints_ok=not self.model.limit_violations(js.q, tol=1e-3),
                feed_done=self._feed_done,
            )
        )
        self._references(t, cmd.state, depth)
        if cmd.hold:
            dq, tick_time = self._zero, 0.0
        else:
            res = self.qp.controller.solve(js.dq)
            self._solver_ok = res.ok
            dq, tick_time = res.dq, res.tick_time
        self.backend.command_velocity(dq)
        self.backend.step()
        return TickLog(t, cmd.state, lateral, angle, depth, dq, tick_time)

    def run(self, seconds: float, until_done: bool = True) -> list[TickLog]:
        """Tick for ``seconds`` [s] of backend time (or until done / fault)."""
        logs = []
        for _ in range(round(seconds / self.backend.dt)):
            logs.append(self.tick())
            if until_done and self.supervisor.state in (State.DONE, State.FAULT):
                break
        return logs

    def _references(self, t: float, state: State, depth: float) -> None:
        target = self.qp.target
        if state is not self._phase:  # entering a state: (re)plan its reference
            if state is State.DRILL:
                self.feed.start(t, max(depth, self._d_ref), self.planned_depth)
                self._feed_done = False
            elif state is State.RETRACT:
                self.retract.start(t, depth, -self.standoff)
            self._phase = state
        rate = 0.0
        if state in (State.APPROACH, State.ALIGN):
            self._d_ref = -self.standoff
        elif state is State.DRILL:
            self._d_ref, rate, self._feed_done = self.feed.sample(t)
        elif state is State.RETRACT:
            self._d_ref, rate, _ = self.retract.sample(t)
        target.set(depth_ref=self._d_ref, depth_rate=rate, depth_estimate=target.depth_estimate)
