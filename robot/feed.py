"""References for the drilling loop: feed profiles and the approach (ruckig, through
:mod:`planning.trajectory`).

* :class:`FeedProfile` — the seam: a 1-D motion along the axis, ``start`` then ``sample``;
  :class:`LinearFeed` — a constant-speed ramp (the first round's placeholder, kept for tests);
* :class:`RuckigFeed` — the default :class:`FeedProfile`: the depth along the planned axis
  from the current depth (and rate) to the depth stop (or back to the stand-off), time-optimal
  under a feed rate, acceleration and jerk limit (:class:`planning.trajectory.FeedLimits`).  The
  depth lives in the path frame, so a moving jaw needs no re-planning: the path tasks carry
  the axis's motion as feed-forward.
* :class:`TaskSpaceApproach` — the approach to the pre-entry pose: ruckig's *online*
  interface (:class:`planning.trajectory.OnlineTrajectory`) on six coordinates, the pre-entry
  point in ``base`` (3) and the rotation vector ``θ`` from the planned axis to the drill axis
  (3), from the tip's current pose to ``θ = 0`` at the pre-entry point.  Every tick the target
  is **re-set to where the tracked axis is now** (with its velocity), so a patient who moves
  during the approach is met in motion without a velocity jump.  The controller tracks a
  *virtual* path frame built from the trajectory's state::

      R_v = exp(θ) · R_path ,   o_v = p + standoff · z_v

  (its origin ``standoff`` below the reference point ``p`` along its axis ``z_v``, so the
  approach depth reference ``−standoff`` puts the tip on ``p``), with the trajectory's velocity
  as feed-forward.

Units: m, rad, s.
"""

from __future__ import annotations

import abc
import math

import numpy as np

from navigation.tracking.pose_filter import exp3
from planning.errors import InputError
from planning.se3 import Array
from planning.trajectory import FeedLimits, Limits, OnlineTrajectory, point_to_point

#: Default approach limits: position [m/s, m/s², m/s³] and rotation [rad/s, rad/s², rad/s³].
APPROACH_LINEAR = (0.04, 0.2, 2.0)
APPROACH_ANGULAR = (0.4, 2.0, 20.0)


class FeedProfile(abc.ABC):
    """A 1-D motion along the axis: ``start`` then ``sample``."""

    @abc.abstractmethod
    def start(self, t: float, d_from: float, d_to: float, rate_from: float = 0.0) -> None:
        """Plan from depth ``d_from`` [m] (moving at ``rate_from`` [m/s]) to ``d_to`` [m]
        starting at ``t`` [s]."""

    @abc.abstractmethod
    def sample(self, t: float) -> tuple[float, float, bool]:
        """``(depth [m], rate [m/s], done)`` at ``t``."""


class LinearFeed(FeedProfile):
    """Constant-speed ramp (``speed`` [m/s]); ignores ``rate_from``."""

    def __init__(self, speed: float) -> None:
        if not (math.isfinite(speed) and speed > 0):
            raise InputError(field="feed speed", value=speed, expected="> 0 m/s")
        self.speed = float(speed)
        self._t0, self._d0, self._d1 = 0.0, 0.0, 0.0

    def start(self, t: float, d_from: float, d_to: float, rate_from: float = 0.0) -> None:
        self._t0, self._d0, self._d1 = t, d_from, d_to

    def sample(self, t: float) -> tuple[float, float, bool]:
        span = self._d1 - self._d0
        dur = abs(span) / self.speed
        if t - self._t0 >= dur:
            return self._d1, 0.0, True
        sign = 1.0 if span >= 0 else -1.0
        return self._d0 + sign * self.speed * (t - self._t0), sign * self.speed, False


class RuckigFeed(FeedProfile):
    """Time-optimal jerk-limited depth profile (see the module docstring).

    ``kind``: ``"feed"`` (into bone: ``limits.feed_*``) or ``"retract"`` (``retract_*``)."""

    def __init__(self, limits: FeedLimits | None = None, kind: str = "feed") -> None:
        if kind not in ("feed", "retract"):
            raise InputError(field="kind", value=kind, expected="'feed' or 'retract'")
        self.limits = limits or FeedLimits()
        self.kind = kind
        self._lim: Limits = self.limits.feed() if kind == "feed" else self.limits.retract()
        self._seg = None
        self._t0 = 0.0
        self._d1 = 0.0

    @property
    def speed(self) -> float:
        """The profile's speed limit [m/s]."""
        return float(self._lim.max_velocity[0])

    def start(self, t: float, d_from: float, d_to: float, rate_from: float = 0.0) -> None:
        """Plan from depth ``d_from`` (at rate ``rate_from`` [m/s]) to rest at ``d_to`` [m]."""
        v0 = max(-self.speed, min(self.speed, float(rate_from)))
        self._seg = point_to_point(
            [d_from], [d_to], self._lim, start_velocity=[v0], label=self.kind
        )
        self._t0, self._d1 = float(t), float(d_to)

    @property
    def duration(self) -> float:
        return 0.0 if self._seg is None else self._seg.duration

    def sample(self, t: float) -> tuple[float, float, bool]:
        if self._seg is None:
            return self._d1, 0.0, True
        s = t - self._t0
        if s >= self._seg.duration:
            return self._d1, 0.0, True
        st = self._seg.sample(max(0.0, s))
        return float(st.position[0]), float(st.velocity[0]), False


def _rotvec_between(a: Array, b: Array) -> Array:
    """Rotation vector turning unit vector ``a`` onto ``b`` (minimal rotation)."""
    c = np.cross(a, b)
    s = float(np.linalg.norm(c))
    ang = math.atan2(s, float(a @ b))
    if s < 1e-12:
        return np.zeros(3)
    return c * (ang / s)


class TaskSpaceApproach:
    """Online ruckig approach to the pre-entry pose (module docstring).

    ``standoff`` [m] must match the supervisor's; ``linear`` / ``angular``: (velocity,
    acceleration, jerk) limits; ``dt`` [s]: the control period; ``retarget_tol`` [m, rad]:
    ruckig re-plans when the target moved by more than this from where it was last set (a new
    camera frame), not at every tick (its velocity is part of the target).
    """

    def __init__(
        self,
        standoff: float,
        dt: float = 1e-3,
        linear: tuple[float, float, float] = APPROACH_LINEAR,
        angular: tuple[float, float, float] = APPROACH_ANGULAR,
        retarget_tol: float = 2e-6,
    ) -> None:
        if not (math.isfinite(standoff) and 0.0 < standoff <= 0.05):
            raise InputError(field="standoff", value=standoff, expected="in (0, 0.05] m")
        self.standoff = float(standoff)
        self.dt = float(dt)
        self.limits = Limits(
            np.array([linear[0]] * 3 + [angular[0]] * 3),
            np.array([linear[1]] * 3 + [angular[1]] * 3),
            np.array([linear[2]] * 3 + [angular[2]] * 3),
        )
        self.otg: OnlineTrajectory | None = None
        self.active = False
        self.retarget_tol = float(retarget_tol)
        self.retargets = 0
        self._last: tuple[Array, Array] | None = None

    def _target(self, T_path: Array, v: Array | None, w: Array | None) -> tuple[Array, Array]:
        z, o = T_path[:3, 2], T_path[:3, 3]
        p = o - self.standoff * z
        vel = np.zeros(6)
        if v is not None:
            vel[:3] = v
            if w is not None:
                vel[:3] += np.cross(w, p - o)
        return np.concatenate([p, np.zeros(3)]), vel

    def start(self, T_base_tip: Array, v_tip: Array, T_base_path: Array) -> None:
        """Begin at the tip's pose and velocity [m/s], toward the axis ``T_base_path``."""
        theta = _rotvec_between(T_base_path[:3, 2], T_base_tip[:3, 2])
        x0 = np.concatenate([T_base_tip[:3, 3], theta])
        v0 = np.concatenate([np.asarray(v_tip, float), np.zeros(3)])
        v0 = np.clip(v0, -self.limits.max_velocity, self.limits.max_velocity)
        target, _ = self._target(T_base_path, None, None)
        self.otg = OnlineTrajectory(x0, self.limits, self.dt, target, v0)
        self._last = None
        self.active = True

    def step(
        self, T_base_path: Array, v_path: Array | None = None, w_path: Array | None = None
    ) -> tuple[Array, Array, Array, bool]:
        """Re-target on the current axis (and its velocity), advance one period and return the
        virtual path frame ``T_v``, its origin's velocity [m/s] and angular velocity [rad/s] and
        whether the move is finished."""
        if self.otg is None:
            raise InputError(field="approach", value="not started", expected="start() first")
        target, tvel = self._target(T_base_path, v_path, w_path)
        tvel = np.clip(tvel, -0.9 * self.limits.max_velocity, 0.9 * self.limits.max_velocity)
        last = self._last
        if (
            last is None
            or np.abs(target - last[0]).max() > self.retarget_tol
            or np.abs(tvel - last[1]).max() > self.retarget_tol / 0.02
        ):
            self._last = (target, tvel)
            self.retargets += 1
            st = self.otg.step(target, tvel)
        else:  # the target moves on as planned (its velocity): no need to re-plan
            st = self.otg.step()
        p, theta = st.position[:3], st.position[3:]
        pd, thd = st.velocity[:3], st.velocity[3:]
        R_v = exp3(theta) @ T_base_path[:3, :3]
        z_v = R_v[:, 2]
        T = np.eye(4)
        T[:3, :3] = R_v
        T[:3, 3] = p + self.standoff * z_v
        w = thd + (np.zeros(3) if w_path is None else np.asarray(w_path, float))
        v = pd + self.standoff * np.cross(w, z_v)
        return T, v, w, self.otg.finished


__all__ = [
    "APPROACH_ANGULAR",
    "APPROACH_LINEAR",
    "FeedProfile",
    "LinearFeed",
    "RuckigFeed",
    "TaskSpaceApproach",
]
