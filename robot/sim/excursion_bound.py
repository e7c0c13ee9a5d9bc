"""A jaw jerk's excursion that no reaction could avoid: a physics lower bound per scenario.

A jerk of the jaw with the bur in bone moves the hole away from the bur.  Whatever the
controller does, it can react only once some sensor has seen the motion, and then only as fast
as the arm accelerates.  :func:`excursion_bound` computes, from the scenario alone (the jerk's
displacement and ramp, the engaged depth at its onset) and the documented limits of the
sensors and of the arm — never from a trial's outcome — the smallest sideways travel of the
bur in bone that any reaction allows.

The jerk (:class:`navigation.sim.jaw_motion.Jerk`): a cosine ramp ``s(t) = S (1 − cos πt/T)/2``
over ``T`` = ``duration``, split along the drill into the part onto the drill ``S_onto``
(> 0: the bone comes onto the bur, the engagement deepens) and the part across it
``S_lat`` (its magnitude).  With the arm not yet reacting, the engaged depth is
``d(t) = d₀ + s_onto(t)``.

1. **Detection** ``t_d`` — the earliest of
   * the flange's force/torque sensor (:mod:`robot.sim.ft_sensor`): the first ``t`` at which
     the hole wall's lateral force (:class:`robot.sim.drilling_load.HoleWall`, elastic then
     cut: ``F_lat = min(k_eff(d)·max(0, s_lat − c), q·d)`` with ``k_eff(d) = k·d / (1 +
     k·d / k_bur)``) or the contact force of bone pushed onto the bur
     (``F_ax = g·max(0, ṡ_onto)``, :class:`robot.sim.drilling_load.DrillingLoad`) reaches
     ``ft_detect`` (2 N: twice the per-axis noise of one sample while cutting — a
     generous, i.e. early, threshold), plus the sensor's latency and one sample period;
   * the camera: the first ``t`` at which the jaw has moved ``camera_detect`` (0.1 mm: one
     σ of a frame's noise — generous again), plus the camera's latency (an exposure exactly
     then: no frame period waited).
2. **The arm's best reaction** from ``t_d``: the tip may lift out along the drill and follow
   the jaw sideways *at once and independently*, each from rest at the arm's largest tip
   acceleration ``a`` up to its largest tip speed ``v`` in that direction
   (:class:`ArmReach`; in the campaign from the joint limits through the Jacobian at the
   onset, ``a = Σ_i |u·J_i| a_max,i``: more than the arm can give in any one direction, and
   both at once is more than it can give at all).  The distance covered ``τ`` after
   ``t_d``: ``R(τ) = ½ a τ²`` up to ``v/a``, ``v²/2a + v (τ − v/a)`` after.
3. **In bone** at least until ``t_exit``, the first ``t ≥ t_d`` with
   ``d₀ + s_onto(t) − R_lift(t − t_d) ≤ 0``.
4. **The bound**: the bur's sideways travel relative to the bone while certainly in bone,

       gap = max_{t < t_exit} max(0, s_lat(t) − R_follow(t − t_d)),
       min_excursion_bound = max(0, gap − r_drill),

   the excursion's lower bound (:mod:`robot.sim.excursion`: the planned hole's radius
   ``r_drill`` cut anyway), ``gap`` itself that of the campaign's ``sideways_mm``.  The
   **lift-only** bound (the reaction of the current design when the wall's force is not
   felt: straight out, no following) is the same with ``R_follow = 0``.

Both are lower bounds: every step favours the arm (early detection, both accelerations at
once, no servo lag, the feed's own advance over the detection time, ~0.03 mm, left out).  A
trial whose bound already exceeds the limit (0.5 mm) is beyond any reaction's reach;
one below it was avoidable in principle.  Simplifications (named): the tip on the planned axis
at the onset (its lateral error there, ~0.05 mm, neither added nor subtracted); the jerk's
rotation none (the campaign's jerks translate).  Units: m, s, N.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from planning.errors import InputError
from planning.se3 import Array
from robot.sim.closed_loop import ClosedLoopTrial
from robot.sim.drilling_load import HoleWall
from robot.sim.excursion import DRILL_RADIUS
from robot.sim.fault_inject import Scenario, jerk_direction

#: The time step [s] of the bound's evaluation.
STEP = 1e-5
#: The longest time [s] looked at after the onset (a bur never out: the bound over it).
HORIZON = 1.0


def _positive(v: float, name: str) -> float:
    x = float(v)
    if not (math.isfinite(x) and x > 0.0):
        raise InputError(field=name, value=v, expected="a finite value > 0")
    return x


@dataclass(frozen=True)
class ArmReach:
    """The arm tip's best motion in one direction: ``accel`` [m/s²] and ``speed`` [m/s]."""

    accel: float
    speed: float

    def __post_init__(self) -> None:
        _positive(self.accel, "ArmReach.accel")
        _positive(self.speed, "ArmReach.speed")

    def distance(self, tau: Array) -> Array:
        """The distance [m] covered ``tau`` [s] after starting from rest (0 for ``tau`` ≤ 0)."""
        tau = np.maximum(np.asarray(tau, dtype=float), 0.0)
        a, v = self.accel, self.speed
        t1 = v / a
        return np.where(tau <= t1, 0.5 * a * tau * tau, 0.5 * v * t1 + v * (tau - t1))

    @classmethod
    def from_jacobian(cls, J_lin: Array, a_max: Array, v_max: Array, u: Array) -> ArmReach:
        """The reach along unit ``u`` of a tip with linear Jacobian ``J_lin`` (3×n) under the
        joint limits ``a_max`` [rad/s²], ``v_max`` [rad/s]: ``Σ_i |u·J_i| · limit_i``."""
        u = np.asarray(u, dtype=float)
        n = float(np.linalg.norm(u))
        if not n > 0.0:
            raise InputError(field="u", value=u.tolist(), expected="a non-zero direction")
        w = np.abs((u / n) @ np.asarray(J_lin, dtype=float))
        return cls(float(w @ np.asarray(a_max, float)), float(w @ np.asarray(v_max, float)))


@dataclass(frozen=True)
class Sensing:
    """The fastest detection's parameters (module docstring): the force/torque sensor's
    ``ft_detect`` [N], ``ft_latency`` and ``ft_period`` [s] (:mod:`robot.sim.ft_sensor`), the
    wall (:class:`robot.sim.drilling_load.HoleWall`), the contact force's ``contact_gain``
    [N·s/m] (the thrust over the feed rate), the camera's ``camera_detect`` [m] and
    ``camera_latency`` [s]."""

    ft_detect: float = 2.0
    ft_latency: float = 1e-3
    ft_period: float = 1e-3
    wall: HoleWall | None = None
    contact_gain: float = 15.0 / 6e-3
    camera_detect: float = 1e-4
    camera_latency: float = 0.02

    def __post_init__(self) -> None:
        for name in ("ft_detect", "ft_period", "contact_gain", "camera_detect"):
            _positive(getattr(self, name), f"Sensing.{name}")
        for name in ("ft_latency", "camera_latency"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise InputError(field=f"Sensing.{name}", value=v, expected="a finite value ≥ 0")


@dataclass(frozen=True)
class JerkBound:
    """The bound's figures: ``detect_time`` [s after the onset] and by which sensor
    (``"force"`` / ``"camera"``), ``exit_time`` [s] (``inf``: never out within
    :data:`HORIZON`), ``gap`` and ``excursion`` [m] (the best reaction), ``lift_gap`` and
    ``lift_excursion`` [m] (lifting only)."""

    detect_time: float
    detected_by: str
    exit_time: float
    gap: float
    excursion: float
    lift_gap: float
    lift_excursion: float


def excursion_bound(
    lateral: float,
    onto: float,
    duration: float,
    depth0: float,
    lift: ArmReach,
    follow: ArmReach,
    sensing: Sensing | None = None,
    radius: float = DRILL_RADIUS,
) -> JerkBound:
    """The lower bound (module docstring) of a jerk ``lateral`` [m] across the drill (its
    magnitude) and ``onto`` [m] along it (> 0 onto the drill) ramped over ``duration`` [s],
    the bur ``depth0`` [m] in bone at the onset; ``lift`` / ``follow``: the arm's reach
    along the drill and sideways.

    Raises:
        InputError: a negative ``lateral``, ``depth0`` or ``radius``, a non-finite ``onto``
            or a ``duration`` not > 0.
    """
    for name, v in (("lateral", lateral), ("depth0", depth0), ("radius", radius)):
        if not (math.isfinite(v) and v >= 0.0):
            raise InputError(field=name, value=v, expected="a finite value ≥ 0")
    if not math.isfinite(onto):
        raise InputError(field="onto", value=onto, expected="a finite displacement [m]")
    T = _positive(duration, "duration")
    s = sensing or Sensing()
    wall = s.wall or HoleWall()
    t = np.arange(0.0, HORIZON, STEP)
    u = np.minimum(t / T, 1.0)
    ramp = 0.5 - 0.5 * np.cos(math.pi * u)
    rate = np.where(t < T, 0.5 * math.pi / T * np.sin(math.pi * u), 0.0)  # d ramp / dt
    s_lat, s_onto = lateral * ramp, onto * ramp
    depth = np.maximum(depth0 + s_onto, 0.0)
    k = wall.stiffness * depth
    k_eff = k / (1.0 + k / wall.bur_stiffness)
    f_lat = np.minimum(k_eff * np.maximum(s_lat - wall.clearance, 0.0), wall.side_cutting * depth)
    f_ax = s.contact_gain * np.maximum(onto * rate, 0.0) * (depth > 0.0)
    t_det = {
        "force": _first(t, np.maximum(f_lat, f_ax) >= s.ft_detect) + s.ft_latency + s.ft_period,
        "camera": _first(t, math.hypot(lateral, onto) * ramp >= s.camera_detect) + s.camera_latency,
    }
    by = min(t_det, key=t_det.__getitem__)
    t_d = t_det[by]
    tau = t - t_d
    out = (t >= t_d) & (depth0 + s_onto - lift.distance(tau) <= 0.0)
    t_exit = _first(t, out)
    inside = t < t_exit
    gap = float(np.max(np.maximum(s_lat - follow.distance(tau), 0.0)[inside], initial=0.0))
    lift_gap = float(np.max(s_lat[inside], initial=0.0))
    return JerkBound(
        float(t_d), by, float(t_exit), gap, max(0.0, gap - radius), lift_gap,
        max(0.0, lift_gap - radius),
    )  # fmt: skip


def scenario_bound(
    trial: ClosedLoopTrial, sc: Scenario, T_base_path: np.ndarray, depth0: float
) -> JerkBound | None:
    """A jerk's physics lower bound (:mod:`robot.sim.excursion_bound`) from the scenario, the
    bur's depth at the onset, the sensors' and the wall's parameters and the arm's joint
    limits through its Jacobian there; ``None`` for a fault that does not move the jaw."""
    d_path = jerk_direction(sc)
    if d_path is None:
        return None
    shift = sc.params["shift_mm"] * 1e-3
    d_base = T_base_path[:3, :3] @ d_path
    z = trial.model.R_tip[:, 2]
    lat = d_base - (d_base @ z) * z
    model, load = trial.model, trial.load
    spec = trial.session.sensor.spec if trial.session and trial.session.sensor else None
    sensing = Sensing(
        ft_detect=2.0 * (spec.cutting_noise if spec else 1.0),
        ft_latency=spec.latency if spec else 1e-3,
        ft_period=1.0 / spec.rate if spec else 1e-3,
        wall=load.wall,
        contact_gain=max(float(load.contact_gain), 1e-9),
        camera_latency=trial.scene.feed.latency,
    )
    J = model.J_lin
    lift = ArmReach.from_jacobian(J, model.a_max, model.v_max, -z)
    n = float(np.linalg.norm(lat))
    follow = ArmReach.from_jacobian(J, model.a_max, model.v_max, lat if n > 1e-9 else -z)
    onto = -float(d_base @ z) * shift  # > 0: the bone comes onto the bur
    return excursion_bound(
        n * shift, onto, sc.params["duration"], max(depth0, 0.0), lift, follow, sensing
    )


def bound_keys(b: JerkBound | None) -> dict[str, Any]:
    """A trial's bound keys (mm, ms): zero for a fault that does not move the jaw."""
    if b is None:
        return {"min_excursion_bound_mm": 0.0, "min_sideways_bound_mm": 0.0,
                "lift_only_bound_mm": 0.0, "lift_only_sideways_bound_mm": 0.0,
                "bound_detect_ms": None, "bound_detected_by": None}  # fmt: skip
    seen = math.isfinite(b.detect_time)
    return {
        "min_excursion_bound_mm": round(b.excursion * 1e3, 4),
        "min_sideways_bound_mm": round(b.gap * 1e3, 4),
        "lift_only_bound_mm": round(b.lift_excursion * 1e3, 4),
        "lift_only_sideways_bound_mm": round(b.lift_gap * 1e3, 4),
        "bound_detect_ms": round(b.detect_time * 1e3, 2) if seen else None,
        "bound_detected_by": b.detected_by if seen else None,
    }


def _first(t: Array, mask: Array) -> float:
    """The first ``t`` where ``mask`` holds (``inf``: nowhere)."""
    i = np.flatnonzero(mask)
    return float(t[i[0]]) if len(i) else math.inf


__all__ = [
    "HORIZON",
    "STEP",
    "ArmReach",
    "JerkBound",
    "Sensing",
    "bound_keys",
    "excursion_bound",
    "scenario_bound",
]
