"""Drilling forces on the simulated bur and the arm's joint compliance: the tip deflects.

A real arm is not rigid and drilling pushes back.  Per control tick (:meth:`DrillingLoad.apply`),
from the TRUE tip (PyBullet's link frame) relative to the planned entry and axis in the jaw:

* **thrust** — while the bur cuts (the loop feeding, the tip below the entry plane), bone
  pushes back along the drill with ``thrust`` [N], ramped in over the first ``ramp_depth`` [m];
* **lateral force on a sloped crest** — while cutting within ``crest_depth`` [m] of the entry,
  the bur skids down the crest's slope: ``lateral`` [N] across the drill, toward the buccal
  side (ct +x, the phantom's downhill side);
* the force builds and fades with the time constant ``tau`` [s] (the bur engaging);
* **contact force of bone pushed onto the bur** — the bur cuts bone only at about the feed it
  is driven at (``feed_rate`` [m/s], the trial's feed, at which it takes ``thrust``); bone that
  comes onto the bur faster — the TRUE tip's depth rate ``v`` above ``feed_rate``, whatever
  moves, the arm or the jaw — pushes back harder: ``contact_gain · (v − feed_rate)`` [N] along
  the drill, with ``contact_gain`` = ``thrust / feed_rate`` (default: the cutting force grows
  about linearly with the feed per revolution, Merchant's model as used for bone drilling),
  filtered by ``contact_tau`` [s]: the cutting force follows a change of feed within about half
  a revolution of the bur (25 ms at 1200 rpm, a common osteotomy speed; a 2 ms constant made a
  rigid arm's 0.2 mm/s feed ripple read as bone advancing at 700 N/s).  While the tip is
  below the entry plane, cutting or not (a dwell, a hold, a retract).  On a compliant arm the
  rate is the undeflected tip's (the motors' and the jaw's motion) and the cutting "dashpot"
  acts in series with the arm's spring along the drill (``c = compliance · |Jᵀ axis|²``
  [m/N]): the force follows with the time constant ``contact_tau + contact_gain · c`` — the
  physical series spring–damper (bone pushed onto the bur at ``v`` loads the arm's spring at
  ``v / c`` N/s), and what keeps the explicit 1 ms step stable;
* **joint compliance** — the load's joint torques ``τ = Jᵀ F`` (PyBullet's own Jacobian at the
  tip) deflect each joint by ``τ · compliance`` [rad/(N·m)]
  (:meth:`robot.sim.world.World.set_deflection`): the links move, the motor encoders the
  controller reads do not.

The magnitudes are the error model's (``joint_compliance_rad_per_nm``, ``drill_thrust_n``,
``crest_lateral_force_n``, with their sources in :data:`navigation.sim.error_model.SOURCES`).
Simplifications (named): the bone surface is the plane through the entry across the planned
axis; the force is quasi-static (no chatter, no torque about the drill); the compliance is
diagonal in joint space (no link bending); the contact force acts along the drill only (no
side-cutting resistance of the hole's wall).  With ``compliance`` 0 the arm is rigid: the force
is still computed (the flange's force/torque sensor reads it, :mod:`robot.sim.ft_sensor`), no
joint deflects.  Units: N, m, rad, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planning.errors import InputError
from planning.se3 import Array
from robot.sim.world import World


@dataclass
class DrillingLoad:
    """The load model (module docstring); ``T_base_ct`` is read from the scene each tick."""

    compliance: float = 0.0
    thrust: float = 0.0
    lateral: float = 0.0
    crest_depth: float = 1.0e-3
    ramp_depth: float = 0.5e-3
    tau: float = 0.05
    feed_rate: float = 2e-3
    contact_gain: float | None = None
    contact_tau: float = 0.025

    def __post_init__(self) -> None:
        if self.contact_gain is None:
            self.contact_gain = self.thrust / self.feed_rate if self.feed_rate > 0 else 0.0
        for name in ("compliance", "thrust", "lateral", "crest_depth", "ramp_depth", "tau",
                     "feed_rate", "contact_gain", "contact_tau"):  # fmt: skip
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise InputError(field=name, value=v, expected="a finite value ≥ 0")
        for name in ("tau", "feed_rate", "contact_tau"):
            if getattr(self, name) <= 0.0:
                raise InputError(field=name, value=getattr(self, name), expected="> 0")
        self.force = np.zeros(3)  # the total force [N] on the bur in base
        self._cut = np.zeros(3)  # its cutting part (thrust, crest), filtered by tau
        self.contact = 0.0  # the contact force's magnitude [N] (along −axis)
        self._depth: float | None = None  # the undeflected tip's depth at the last tick [m]
        self._offset = np.zeros(3)  # the tip's displacement by the deflection set [m, base]
        self.depth = 0.0  # the TRUE depth now [m]

    @property
    def active(self) -> bool:
        """Any force at all (no force: nothing to do)."""
        return self.thrust > 0.0 or self.lateral > 0.0 or self.contact_gain > 0.0

    def contact_force(self, rate: float) -> float:
        """The steady contact force [N] at the depth rate ``rate`` [m/s] (module docstring)."""
        return self.contact_gain * max(0.0, rate - self.feed_rate)

    def force_on_tip(self, depth: float, cutting: bool, axis: Array, buccal: Array) -> Array:
        """The steady force [N] in base on the bur at ``depth`` [m] below the entry plane
        (``cutting``: the loop is feeding); ``axis`` the drill direction into bone,
        ``buccal`` the crest's downhill direction (both unit, base)."""
        F = np.zeros(3)
        if not cutting or depth <= 0.0:
            return F
        ramp = min(1.0, depth / self.ramp_depth) if self.ramp_depth > 0 else 1.0
        F -= self.thrust * ramp * axis
        if depth < self.crest_depth and self.lateral > 0.0:
            side = buccal - (buccal @ axis) * axis
            n = np.linalg.norm(side)
            if n > 0:
                F += self.lateral * side / n
        return F

    def apply(
        self,
        world: World,
        T_base_ct: Array,
        entry_ct: Array,
        axis_ct: Array,
        cutting: bool,
        p_tip: Array | None = None,
    ) -> Array:
        """The load now (``p_tip``: the TRUE tip in base, default PyBullet's): the world's
        joint deflection set (a compliant arm); returns the force [N] in base."""
        if not self.active:
            return self.force
        p_tip = world.link_pose("tip")[:3, 3] if p_tip is None else p_tip
        axis = T_base_ct[:3, :3] @ axis_ct
        entry = T_base_ct[:3, :3] @ entry_ct + T_base_ct[:3, 3]
        self.depth = depth = float((p_tip - entry) @ axis)
        nominal = float((p_tip - self._offset - entry) @ axis)  # the undeflected tip's
        rate = 0.0 if self._depth is None else (nominal - self._depth) / world.dt
        self._depth = nominal
        J = world.tip_jacobian() if self.compliance > 0.0 else None
        target = self.force_on_tip(depth, cutting, axis, T_base_ct[:3, 0])
        self._cut = self._cut + (1.0 - math.exp(-world.dt / self.tau)) * (target - self._cut)
        push = self.contact_force(rate) if depth > 0.0 else 0.0
        tau_c = self.contact_tau
        if J is not None:  # the arm's spring along the drill in series (module docstring)
            tau_c += self.contact_gain * self.compliance * float(np.sum((J.T @ axis) ** 2))
        self.contact += (1.0 - math.exp(-world.dt / tau_c)) * (push - self.contact)
        self.force = self._cut - self.contact * axis
        if J is None:
            return self.force
        dq = self.compliance * (J.T @ self.force)
        if float(np.abs(self.force).max()) <= 1e-6:
            dq = np.zeros(len(world.joint_indices))
        world.set_deflection(dq)
        self._offset = J @ dq
        return self.force


__all__ = ["DrillingLoad"]
