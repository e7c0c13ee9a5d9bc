"""Drilling forces on the simulated bur and the arm's joint compliance: the tip deflects.

A real arm is not rigid and drilling pushes back.  Per control tick (:meth:`DrillingLoad.apply`),
from the TRUE tip (PyBullet's link frame) relative to the planned entry and axis in the jaw:

* **thrust** — while the bur cuts (the loop feeding, the tip below the entry plane), bone
  pushes back along the drill with ``thrust`` [N], ramped in over the first ``ramp_depth`` [m];
* **lateral force on a sloped crest** — while cutting within ``crest_depth`` [m] of the entry,
  the bur skids down the crest's slope: ``lateral`` [N] across the drill, toward the buccal
  side (ct +x, the phantom's downhill side);
* the force builds and fades with the time constant ``tau`` [s] (the bur engaging);
* **joint compliance** — the load's joint torques ``τ = Jᵀ F`` (PyBullet's own Jacobian at the
  tip) deflect each joint by ``τ · compliance`` [rad/(N·m)]
  (:meth:`robot.sim.world.World.set_deflection`): the links move, the motor encoders the
  controller reads do not.

The magnitudes are the error model's (``joint_compliance_rad_per_nm``, ``drill_thrust_n``,
``crest_lateral_force_n``, with their sources in :data:`navigation.sim.error_model.SOURCES`).
Simplifications (named): the bone surface is the plane through the entry across the planned
axis; the force is quasi-static (no chatter, no torque about the drill); the compliance is
diagonal in joint space (no link bending).  Units: N, m, rad.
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

    def __post_init__(self) -> None:
        for name in ("compliance", "thrust", "lateral", "crest_depth", "ramp_depth", "tau"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise InputError(field=name, value=v, expected="a finite value ≥ 0")
        if self.tau <= 0.0:
            raise InputError(field="tau", value=self.tau, expected="> 0 s")
        self.force = np.zeros(3)

    @property
    def active(self) -> bool:
        """Any load at all (a rigid arm or no force: nothing to do)."""
        return self.compliance > 0.0 and (self.thrust > 0.0 or self.lateral > 0.0)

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
        """Set the world's joint deflection for the load now (``p_tip``: the TRUE tip in base,
        default PyBullet's); returns the force [N] in base."""
        if not self.active:
            return self.force
        p_tip = world.link_pose("tip")[:3, 3] if p_tip is None else p_tip
        axis = T_base_ct[:3, :3] @ axis_ct
        entry = T_base_ct[:3, :3] @ entry_ct + T_base_ct[:3, 3]
        depth = float((p_tip - entry) @ axis)
        target = self.force_on_tip(depth, cutting, axis, T_base_ct[:3, 0])
        self.force = self.force + (1.0 - math.exp(-world.dt / self.tau)) * (target - self.force)
        if float(np.abs(self.force).max()) > 1e-6:
            tau = world.tip_jacobian().T @ self.force
            world.set_deflection(self.compliance * tau)
        else:
            world.set_deflection(np.zeros(len(world.joint_indices)))
        return self.force


__all__ = ["DrillingLoad"]
