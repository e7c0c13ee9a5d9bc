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
* **the hole's wall** (:class:`HoleWall`, ``wall``) — the hole as drilled, in the jaw's ct
  frame: per ``bin`` [m] of depth along the planned axis, the lateral centre of the hole there
  (where the bur first cut it).  While the tip is below the surface, the bur's shank at each
  drilled depth (the drill's line from the TRUE tip back to the surface) displaced from that
  centre by ``r`` beyond the ``clearance`` [m] (the hole's radial play over the bur: run-out)
  is pushed back by ``k_eff · (|r| − clearance)``, ``k_eff`` the bone's contact stiffness per
  engaged length ``stiffness`` [N/m per m] × the bin in series with the bur's own bending
  ``bur_stiffness`` [N/m] (and, on a compliant arm, the arm's lateral spring), capped at the
  wall's side-cutting force ``side_cutting`` [N per m engaged] × the bin: above it the bur
  cuts the wall — the hole's centre there moves toward the bur until the force is back at the
  cap (elastic-perfectly-plastic).  The bone moving sideways with the bur in it (a jerk of the
  jaw) thus pushes the bur sideways with up to the side-cutting force, and what the bur does
  not follow it cuts.  On a compliant arm the deflection under the wall's force follows it
  with the time constant ``wall_tau`` [s] (10 ms: the arm's servo does not take a new
  deflection within one 1 ms step; set at once, the stiff wall and the servo's lag grew a
  lateral oscillation of the tip), the sensor reads it at once;
* **joint compliance** — the load's joint torques ``τ = Jᵀ F`` (PyBullet's own Jacobian at the
  tip) deflect each joint by ``τ · compliance`` [rad/(N·m)]
  (:meth:`robot.sim.world.World.set_deflection`): the links move, the motor encoders the
  controller reads do not.

The magnitudes are the error model's (``joint_compliance_rad_per_nm``, ``drill_thrust_n``,
``crest_lateral_force_n``, ``bone_wall_stiffness_n_per_mm2``, ``bur_bending_stiffness_n_per_mm``,
``side_cutting_force_n_per_mm``, ``hole_clearance_mm``, with their sources in
:data:`navigation.sim.error_model.SOURCES`).
Simplifications (named): the bone surface is the plane through the entry across the planned
axis; the bone is uniform (one stiffness and one side-cutting force per engaged length: the
cortical crest, stiffer and stronger, is not told apart); the force is quasi-static (no
chatter, no torque about the drill); the compliance is diagonal in joint space (no link
bending); the wall's resultant acts at the tip (its moment along the shank is left out: the
wall pushes the bur, it does not tilt it); the series springs (bur, arm) are shared by the
engaged bins as if all of them touched the wall; a cut moves the hole's centre toward the bur
(the far wall comes with it: no slack is left behind); the bur's bending is a spring in the
force only (the TRUE tip, PyBullet's link, does not bend).  With ``compliance`` 0 the arm is
rigid: the force is still computed (the flange's force/torque sensor reads it,
:mod:`robot.sim.ft_sensor`), no joint deflects.  Units: N, m, rad, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planning.errors import InputError
from planning.se3 import Array, frame_from_z
from robot.sim.world import World


def _check(obj: object, prefix: str, nonneg: tuple[str, ...], positive: tuple[str, ...]) -> None:
    """Each of ``nonneg`` a finite number ≥ 0 and each of ``positive`` one > 0, else
    :class:`InputError` naming ``prefix + field``."""
    for name in (*nonneg, *positive):
        v = getattr(obj, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise InputError(field=prefix + name, value=v, expected="a finite value ≥ 0")
        if name in positive and v <= 0.0:
            raise InputError(field=prefix + name, value=v, expected="> 0")


@dataclass
class HoleWall:
    """The hole's wall (module docstring): ``stiffness`` [N/m per m engaged], ``bur_stiffness``
    [N/m], ``side_cutting`` [N per m engaged], ``clearance`` [m], depth ``bin`` [m].  The hole
    as drilled is kept in the ct frame (:attr:`centres`: per bin, the hole's lateral centre in
    the planned path's x/y; ``NaN`` where not drilled yet)."""

    stiffness: float = 5.6e7
    bur_stiffness: float = 1.4e5
    side_cutting: float = 7.8e3
    clearance: float = 2e-5
    bin: float = 2.5e-4
    max_depth: float = 0.03

    def __post_init__(self) -> None:
        _check(self, "HoleWall.", ("stiffness", "side_cutting", "clearance"),
               ("bur_stiffness", "bin", "max_depth"))  # fmt: skip
        n = math.ceil(self.max_depth / self.bin)
        self.centres = np.full((n, 2), np.nan)  # [m] in the path frame's x/y, per bin
        self._drilled = np.full((n, 2), np.nan)  # each bin's centre as first drilled [m]
        self.force = np.zeros(3)  # the last wall force on the bur [N, ct]
        self.cut = 0.0  # the largest shift of the hole's centre by cutting so far [m]
        self.contact = False  # any bin in contact at the last evaluation
        self.penetration = 0.0  # the largest penetration beyond the clearance [m]

    @property
    def active(self) -> bool:
        return self.stiffness > 0.0 and self.side_cutting > 0.0

    def reset(self) -> None:
        """Forget the hole (a new one)."""
        self.centres[:] = np.nan
        self._drilled[:] = np.nan
        self.force = np.zeros(3)
        self.cut = 0.0
        self.contact = False

    def evaluate(
        self, p_tip: Array, z_tip: Array, T_ct_path: Array, series_compliance: float = 0.0
    ) -> Array:
        """The wall's force [N, in ct] on the bur with its tip at ``p_tip`` [m, ct], the drill's
        axis ``z_tip`` (unit, ct, into bone), the planned path frame ``T_ct_path`` (its origin
        the entry, z the axis) and an extra ``series_compliance`` [m/N] in series (the arm's
        lateral spring); the hole is cut (and recorded) as it goes."""
        F = self.force = np.zeros(3)
        self.contact = False
        if not self.active:
            return F
        R, o = T_ct_path[:3, :3], T_ct_path[:3, 3]
        tip = R.T @ (np.asarray(p_tip, dtype=float) - o)  # the tip in the path frame
        z = R.T @ np.asarray(z_tip, dtype=float)
        d_tip = float(tip[2])
        if d_tip <= 0.0 or z[2] <= 1e-6:
            return F
        n = min(math.ceil(d_tip / self.bin), len(self.centres))
        # the bins' depths (the last one partly engaged) and the shank's x/y there
        depth = (np.arange(n) + 0.5) * self.bin
        length = np.full(n, self.bin)
        length[-1] = d_tip - (n - 1) * self.bin
        depth[-1] = d_tip - 0.5 * length[-1]
        p = tip[:2] + np.outer((depth - d_tip) / z[2], z[:2])
        c = self.centres[:n]
        fresh = np.isnan(c[:, 0])
        c[fresh] = p[fresh]  # the bur cuts these depths now: the hole is where it is
        self._drilled[:n][fresh] = p[fresh]
        k = self.stiffness * length
        K = float(k.sum())
        series = 1.0 / self.bur_stiffness + max(0.0, series_compliance)
        k_eff = k / (1.0 + K * series)
        cap = self.side_cutting * length
        r = p - c
        dist = np.hypot(r[:, 0], r[:, 1])
        pen = dist - self.clearance
        self.penetration = float(pen.max())  # the largest, this evaluation [m]
        touch = pen > 0.0
        if not touch.any():
            return F
        self.contact = True
        f = np.where(touch, k_eff * np.maximum(pen, 0.0), 0.0)
        over = f > cap
        if over.any():  # the wall is cut: its centre moves toward the bur
            reach = self.clearance + cap[over] / k_eff[over]
            u = r[over] / dist[over, None]
            moved = dist[over] - reach
            c[over] += u * moved[:, None]
            widened = np.hypot(*(c[over] - self._drilled[:n][over]).T)
            self.cut = max(self.cut, float(widened.max()))
            f[over] = cap[over]
        u_all = np.zeros_like(r)
        u_all[touch] = r[touch] / dist[touch, None]
        f_xy = -(f[:, None] * u_all).sum(axis=0)  # toward the hole's centres
        F[:] = R @ np.array([f_xy[0], f_xy[1], 0.0])
        return F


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
    wall: HoleWall | None = None
    wall_tau: float = 0.01

    def __post_init__(self) -> None:
        if self.contact_gain is None:
            self.contact_gain = self.thrust / self.feed_rate if self.feed_rate > 0 else 0.0
        _check(self, "", ("compliance", "thrust", "lateral", "crest_depth", "ramp_depth",
                          "contact_gain"), ("tau", "feed_rate", "contact_tau", "wall_tau"))  # fmt: skip
        self.force = np.zeros(3)  # the total force [N] on the bur in base
        self._cut = np.zeros(3)  # its cutting part (thrust, crest), filtered by tau
        self.contact = 0.0  # the contact force's magnitude [N] (along −axis)
        self._depth: float | None = None  # the undeflected tip's depth at the last tick [m]
        self._offset = np.zeros(3)  # the tip's displacement by the deflection set [m, base]
        self.depth = 0.0  # the TRUE depth now [m]
        self.wall_force = np.zeros(3)  # the hole wall's part of the force [N, base]
        self._wall_slow = np.zeros(3)  # that force as the arm's deflection follows it

    @property
    def active(self) -> bool:
        """Any force at all (no force: nothing to do)."""
        wall = self.wall is not None and self.wall.active
        return self.thrust > 0.0 or self.lateral > 0.0 or self.contact_gain > 0.0 or wall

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
        if self.wall is not None and self.wall.active:
            self.wall_force = self._wall(world, T_base_ct, entry_ct, axis_ct, p_tip, J)
            self.force = self.force + self.wall_force
            a = 1.0 - math.exp(-world.dt / self.wall_tau)
            self._wall_slow = self._wall_slow + a * (self.wall_force - self._wall_slow)
        if J is None:
            return self.force
        # the arm deflects under the wall's force as its servo follows it (wall_tau)
        dq = self.compliance * (J.T @ (self.force - self.wall_force + self._wall_slow))
        if float(np.abs(self.force).max()) <= 1e-6:
            dq = np.zeros(len(world.joint_indices))
        world.set_deflection(dq)
        self._offset = J @ dq
        return self.force

    def _wall(
        self,
        world: World,
        T_base_ct: Array,
        entry_ct: Array,
        axis_ct: Array,
        p_tip: Array,
        J: Array | None,
    ) -> Array:
        """The hole wall's force [N, base] (:class:`HoleWall`) on the undeflected tip (the
        arm's lateral spring in series on a compliant arm)."""
        R_ct_base = T_base_ct[:3, :3].T
        T_ct_path = frame_from_z(np.asarray(axis_ct, dtype=float), np.asarray(entry_ct, float))
        z_base = world.link_pose("tip")[:3, 2]
        p_ct = R_ct_base @ (p_tip - self._offset - T_base_ct[:3, 3])
        series = 0.0
        if J is not None:  # the arm's spring across the drill (mean of the two directions)
            Jc = J.T @ T_base_ct[:3, :3] @ T_ct_path[:3, :2]
            series = self.compliance * 0.5 * float(np.sum(Jc**2))
        F_ct = self.wall.evaluate(p_ct, R_ct_base @ z_base, T_ct_path, series)
        return T_base_ct[:3, :3] @ F_ct


__all__ = ["DrillingLoad", "HoleWall"]
