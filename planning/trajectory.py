"""Jerk-limited motion profiles (ruckig) for the approach and the drilling feed.

Community ruckig computes one time-optimal, jerk-limited move per call (no
intermediate waypoints offline), so a drilling cycle is a chain of segments built
here, each starting from the end state (position, velocity, acceleration) of the
previous one:

* :func:`point_to_point` — a multi-DOF move (joint space or task-space
  coordinates: whatever vector the caller uses), e.g. the approach to the
  pre-entry pose (:func:`pre_entry_pose`);
* :func:`drilling_profile` — the 1-DOF depth ``s`` along the planned axis (path z,
  from the entry) from the stand-off to the planned depth under a feed-rate limit,
  optional pecking, a dwell and the retract;
* :class:`OnlineTrajectory` (:mod:`planning.online_trajectory`) — ruckig's online
  interface, one control period per :meth:`~OnlineTrajectory.step`; changing the
  target (the patient moved) keeps the current position/velocity/acceleration, so
  velocity stays continuous.

:class:`State` and :class:`Limits` live in :mod:`planning.motion`; they and
:class:`OnlineTrajectory` are importable from here too.  Units: metres (or radians for
joints), seconds.  Every limit is checked before it reaches ruckig; bad limits raise
:class:`TrajectoryError` naming the field.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import ruckig
from numpy.typing import ArrayLike

from planning.errors import TrajectoryError
from planning.motion import MM, Limits, State, _vec
from planning.online_trajectory import OnlineTrajectory as OnlineTrajectory  # re-exported
from planning.se3 import Array, as_array


class Segment(ABC):
    """One piece of a profile, defined on ``[0, duration]``."""

    label: str
    duration: float

    @abstractmethod
    def sample(self, t: float) -> State: ...


class RuckigSegment(Segment):
    """A time-optimal jerk-limited move computed offline by ruckig."""

    def __init__(self, trajectory: ruckig.Trajectory, label: str) -> None:
        self.trajectory, self.label = trajectory, label
        self.duration = float(trajectory.duration)

    def sample(self, t: float) -> State:
        p, v, a = self.trajectory.at_time(float(np.clip(t, 0.0, self.duration)))
        return State(np.asarray(p), np.asarray(v), np.asarray(a), self.label)


class DwellSegment(Segment):
    """Hold a position at rest for ``duration`` [s]."""

    def __init__(self, position: Array, duration: float, label: str = "dwell") -> None:
        self.position, self.duration, self.label = (
            np.asarray(position, float),
            float(duration),
            label,
        )

    def sample(self, t: float) -> State:
        z = np.zeros_like(self.position)
        return State(self.position.copy(), z, z.copy(), self.label)


def point_to_point(
    start: ArrayLike,
    target: ArrayLike,
    limits: Limits,
    *,
    start_velocity: ArrayLike | None = None,
    start_acceleration: ArrayLike | None = None,
    label: str = "move",
) -> RuckigSegment:
    """The time-optimal jerk-limited move from ``start`` (at rest unless given) to rest at
    ``target``; position bounds, when set, are checked on the whole move."""
    n = limits.dofs
    p0, p1 = _vec(start, n, "start"), _vec(target, n, "target")
    v0 = np.zeros(n) if start_velocity is None else _vec(start_velocity, n, "start_velocity")
    a0 = (
        np.zeros(n)
        if start_acceleration is None
        else _vec(start_acceleration, n, "start_acceleration")
    )
    limits.check_position(p0, "start")
    limits.check_position(p1, "target")
    inp = ruckig.InputParameter(n)
    inp.current_position, inp.current_velocity = p0.tolist(), v0.tolist()
    inp.current_acceleration, inp.target_position = a0.tolist(), p1.tolist()
    limits._fill(inp)
    traj = ruckig.Trajectory(n)
    try:
        result = ruckig.Ruckig(n).calculate(inp, traj)
    except (ruckig.RuckigError, RuntimeError) as exc:
        raise TrajectoryError(
            str(exc).strip(),
            field=label,
            value="ruckig refused the input",
            expected="valid limits and states",
        ) from None
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise TrajectoryError(field=label, value=str(result), expected="a computable move")
    for i, ext in enumerate(traj.position_extrema):
        lo = None if limits.min_position is None else limits.min_position[i]
        hi = None if limits.max_position is None else limits.max_position[i]
        if (lo is not None and ext.min < lo - 1e-12) or (hi is not None and ext.max > hi + 1e-12):
            raise TrajectoryError(
                field=f"{label} position[{i}]",
                value=f"range {ext.min:g}..{ext.max:g}",
                expected=f"within [{lo}, {hi}] (overshoot from the start velocity)",
            )
    return RuckigSegment(traj, label)


class Profile:
    """Segments played back to back.  ``sample(t)`` holds the final state after the end
    and the initial one before 0."""

    def __init__(self, segments: Sequence[Segment]) -> None:
        if not segments:
            raise TrajectoryError(field="segments", value=0, expected="at least one segment")
        self.segments = tuple(segments)
        self.starts = np.concatenate([[0.0], np.cumsum([s.duration for s in self.segments])])

    @property
    def duration(self) -> float:
        return float(self.starts[-1])

    @property
    def phases(self) -> list[tuple[str, float, float]]:
        """``(label, t_start, t_end)`` for every segment [s]."""
        return [
            (s.label, float(self.starts[i]), float(self.starts[i + 1]))
            for i, s in enumerate(self.segments)
        ]

    def sample(self, t: float) -> State:
        if not np.isfinite(t):
            raise TrajectoryError(field="t", value=t, expected="a finite time [s]")
        i = int(
            np.clip(np.searchsorted(self.starts, t, side="right") - 1, 0, len(self.segments) - 1)
        )
        return self.segments[i].sample(t - self.starts[i])

    def sample_many(self, times: ArrayLike) -> tuple[Array, Array, Array]:
        """Positions, velocities, accelerations at ``times``: three (len(times), n) arrays."""
        states = [self.sample(float(t)) for t in np.asarray(times, dtype=float)]
        return tuple(
            np.stack([getattr(s, k) for s in states])  # type: ignore[return-value]
            for k in ("position", "velocity", "acceleration")
        )

    @property
    def final(self) -> State:
        return self.sample(self.duration)


class ProfileBuilder:
    """Chain moves and dwells, each starting from the end state of the previous one."""

    def __init__(self, start: ArrayLike, limits: Limits) -> None:
        self.limits = limits
        self.segments: list[Segment] = []
        self._end = State(
            _vec(start, limits.dofs, "start"), np.zeros(limits.dofs), np.zeros(limits.dofs)
        )

    def move_to(
        self, target: ArrayLike, label: str = "move", limits: Limits | None = None
    ) -> ProfileBuilder:
        seg = point_to_point(
            self._end.position,
            target,
            limits or self.limits,
            start_velocity=self._end.velocity,
            start_acceleration=self._end.acceleration,
            label=label,
        )
        self.segments.append(seg)
        self._end = seg.sample(seg.duration)
        return self

    def dwell(self, duration: float, label: str = "dwell") -> ProfileBuilder:
        if not (np.isfinite(duration) and 0.0 <= duration <= 600.0):
            raise TrajectoryError(field=f"{label} duration", value=duration, expected="0–600 s")
        if duration > 0:
            self.segments.append(DwellSegment(self._end.position, duration, label))
        return self

    def build(self) -> Profile:
        return Profile(self.segments)


@dataclass(frozen=True)
class FeedLimits:
    """Drilling feed limits along the axis: feed into bone and retract [m/s, m/s², m/s³]."""

    feed_rate: float = 1.0 * MM
    feed_acceleration: float = 10.0 * MM
    feed_jerk: float = 100.0 * MM
    retract_rate: float = 10.0 * MM
    retract_acceleration: float = 50.0 * MM
    retract_jerk: float = 500.0 * MM

    def __post_init__(self) -> None:
        caps = {"feed_rate": 20 * MM, "retract_rate": 100 * MM}
        for name in (
            "feed_rate",
            "feed_acceleration",
            "feed_jerk",
            "retract_rate",
            "retract_acceleration",
            "retract_jerk",
        ):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not (np.isfinite(v) and v > 0)
            ):
                raise TrajectoryError(field=name, value=v, expected="a finite value > 0 (SI units)")
            if name in caps and v > caps[name]:
                raise TrajectoryError(
                    field=name,
                    value=f"{v:g} m/s",
                    expected=f"≤ {caps[name]:g} m/s (given in mm/s?)",
                )

    def feed(self) -> Limits:
        return Limits.uniform(1, self.feed_rate, self.feed_acceleration, self.feed_jerk)

    def retract(self) -> Limits:
        return Limits.uniform(1, self.retract_rate, self.retract_acceleration, self.retract_jerk)


def drilling_profile(
    depth: float,
    feed: FeedLimits | None = None,
    standoff: float = 2 * MM,
    dwell: float = 0.5,
    pecks: int = 1,
) -> Profile:
    """1-DOF profile of the depth ``s`` [m] along the planned axis (0 at the entry, positive
    into bone): from ``−standoff`` feed to ``depth`` at most at ``feed_rate``, in ``pecks``
    equal increments (retracting to the stand-off between them), dwell ``dwell`` [s] and
    retract to ``−standoff``.  Phases: ``feed 1..k``, ``clear 1..k−1``, ``dwell``,
    ``retract``."""
    feed = feed or FeedLimits()
    for name, v, lo, hi in (
        ("depth", depth, 0.5 * MM, 50 * MM),
        ("standoff", standoff, 0.0, 50 * MM),
    ):
        if not (np.isfinite(v) and lo <= v <= hi):
            raise TrajectoryError(
                field=name, value=f"{v:g} m", expected=f"{lo / MM:g}–{hi / MM:g} mm, in metres"
            )
    if isinstance(pecks, bool) or not isinstance(pecks, int) or not (1 <= pecks <= 20):
        raise TrajectoryError(field="pecks", value=pecks, expected="an integer 1–20")
    b = ProfileBuilder([-standoff], feed.feed())
    for i in range(1, pecks + 1):
        b.move_to([depth * i / pecks], f"feed {i}" if pecks > 1 else "feed")
        if i < pecks:
            b.move_to([-standoff], f"clear {i}", feed.retract())
    b.dwell(dwell)
    b.move_to([-standoff], "retract", feed.retract())
    return b.build()


def pre_entry_pose(T_ct_path: ArrayLike, standoff: float = 2 * MM) -> Array:
    """The pose ``standoff`` [m] above the entry on the planned axis (same orientation):
    where the approach ends and the feed starts."""
    T = as_array(T_ct_path, (4, 4), "T_ct_path").copy()
    T[:3, 3] = T[:3, 3] - float(standoff) * T[:3, 2]
    return T
