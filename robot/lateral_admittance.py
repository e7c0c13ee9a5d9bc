"""Lateral admittance: while the bur is in bone, it yields sideways to the wall's force.

A bur in its hole is held by the bone: if the jaw moves sideways (a patient's jerk), the wall
pushes the bur with it, and what the arm does not follow the bur cuts — the hole widens.  The
optical loop sees the jaw's motion a latency and up to a frame late (20 ms + 20.8 ms at
48 FPS), a jerk of 5 mm at 80 mm/s is over in 100 ms: too late.  The flange's force/torque
sensor feels the wall at once (1 ms).  :class:`LateralAdmittance` turns that force into motion:

1. the tared, filtered force across the drill ``F`` [N, base]
   (:attr:`robot.force_monitor.ForceMonitor.lateral_vector`, the direction bone pushes the
   bur), less its **baseline** — ordinary drilling's lateral force (the crest's skid, the
   sensor's drift), followed with the time constant ``baseline_time`` [s] while the admittance
   is not engaged and frozen while it is — above a ``deadband`` commands a tip velocity along
   it,

       ΔF = F − F_base,   v_cmd = (|ΔF| − deadband) / damping · ΔF/|ΔF|,   |v_cmd| ≤ max_speed,

   reached within ``max_accel`` (the admittance's own state ``v`` changes by at most
   ``max_accel·dt`` per tick; the QP's joint acceleration limits then bound what the arm
   does);
2. ``v`` integrates to a lateral **offset** [m, base, across the drill] that the loop adds to
   whatever the QP's target is — the drill's feed, a hold relative to the patient, a hold or
   retract frozen in base — with ``v`` as its feed-forward: the bur goes where the wall pushes
   it, the target's own motion (the tracked patient) on top;
3. the offset is what the wall felt and the target has not shown yet: each tick the target's
   own lateral motion under the tip (the tracked axis catching up with the jaw, in the
   offset's direction) is taken off it (:meth:`LateralAdmittance.consume`), so a motion seen
   by both the wall and the tracker is followed once;
4. out of bone the offset is released toward zero at ``release_speed`` (the target's own
   reference takes over) and ``v`` brakes within ``max_accel``.

**The law: a jaw-velocity observer with a delay-compensated correction** (``observer``, on;
off: the plain law above).  The plain law against the wall is the loop
``x' = −(k/b)·x(t − τ)`` with the wall's stiffness k ≈ 52.5 kN/m (below), b = 30 N·s/m and
τ ≈ 3–4 ms of sensing and servo delay (the sensor's 1 ms latency, the monitor's 4-sample
mean ~1.5 ms, the QP's and the arm's ~1 ms): a delayed first-order loop is stable only for
(k/b)·τ < π/2, and (k/b)·τ = 1750 s⁻¹ × 3 ms = 5.25 — it rings between the walls (~20 ms
period, the force alternating ~2 ↔ 19 N in the fault campaign).  Instead, with the force
above the deadband ``E = ΔF·(1 − deadband/|ΔF|)`` and the bur's own commanded lateral travel
``s(t) = ∫ v dt``:

1. the wall (the jaw) was, ``τ`` ago (the force felt now is that old), where the bur was then
   plus the wall's compression: ``x̂_jaw(t − τ) = s(t − τ) + E/k̂``;
2. its velocity ``v̂_jaw`` is that position's derivative through a first-order filter of
   ``observer_time`` (3 ms: the derivative of the monitor's 0.5 N noise per axis over
   k̂ · 3 ms is ~3 mm/s, against a jerk's 80 mm/s);
3. the force now is predicted (a Smith predictor on the known delay): what was felt, less the
   bur's own travel since, plus the jaw's over τ,
   ``Ê = E − k̂·(s(t) − s(t − τ)) + k̂·τ·v̂_jaw``;
4. the command follows the jaw's velocity (the feed-forward) plus a low-gain correction on the
   predicted force: ``v_cmd = v̂_jaw + Ê / b_c``, ``b_c = k̂·τ / correction_ratio``, capped at
   ``max_speed``, reached within ``max_accel`` as before.

The gain bound: were the prediction worthless (the wall cutting, the delay misjudged), the
correction alone is the delayed loop above with (k/b_c)·τ = ``correction_ratio`` = 1.0 at the
stated τ = 3 ms, below π/2 (phase margin ≈ 33°); b_c = 52.5 kN/m × 3 ms / 1.0 = 157.5 N·s/m at
1.5 mm engaged — it scales with k̂, so the ratio holds at every depth. (A ratio of 0.5 at a
stated 4 ms — b_c = 420 N·s/m — was measured too soft: the bur lagged into the wall's cutting
force on most of the fault campaign's jerks.) With the prediction right (k̂ = k, τ the loop's)
the bur's own motion cancels from ``v̂_jaw`` and ``Ê`` and the loop is ``Ê' = −(k/b_c)·Ê``
without delay (k/b_c = 333 s⁻¹, one tick's step 0.33 < 1); misjudged, a delayed residue is left
— in the 1-D loop (a wall moving 2 mm at 50 mm/s then stopping, the force half the delay late,
the bur the other half) it settles without ringing for a true stiffness 0.5–1.9 × k̂ and a
delay of 2–6 ms, and rings at 8 ms; in steady following at 50 mm/s a true delay of 4 ms already
rings (a limit cycle at the deadband) — the stated delay matters (the plain law rings at every
one of these). In steady following the feed-forward carries the jaw's speed and the force
settles at the deadband (the correction integrates through ``v̂_jaw``, which holds the bur's
own past velocity while the force is steady); where the wall cuts (the force capped, 11.7 N at
1.5 mm) the observer holds the bur's speed and the correction keeps adding to it — it does not
stall. **Stated, not the truth**: k̂ (``stated_stiffness``) is the error model's figures from
configuration — ``wall_stiffness`` 56 N/mm² × the engaged depth (the loop's, never below
``full_engagement``; ``stated_depth`` 1.5 mm without one) in series with ``bur_stiffness`` 140
N/mm — and τ = ``loop_delay`` 3 ms a stated figure of the sensor's and servo's delays (chosen
on the fault campaign: 2, 3, 4, 5 ms tried); the true wall is elastic-plastic, its stiffness
varies with the bone. The history of the bur's travel is counted in ticks of the loop's 1 ms.
Below the deadband (alerted and engaged: below ``release_force``, below) nothing changes (no
command, the observer restarts on the next engagement): ordinary drilling does not move
sideways.

Defaults and their sources: :mod:`robot.admittance_params`.

**Bounded, and confirmed by the tracker** (an independent signal): the force alone cannot tell a
moving jaw from a lateral force of another origin (a sensor's bias step, a cable tug), and a
soft admittance would carry the bur through bone at ``max_speed`` for as long as it lasts.  So
the offset never exceeds ``max_offset`` (3 mm: the offset a jerk at the 80 mm/s peak builds
over the tracker's 40 ms lag, with margin), and an offset above ``confirm_offset`` (0.5 mm,
issue 14's excursion limit) that the tracker has not shown — not consumed back below it —
for ``confirm_time`` (0.25 s: the longest jerk, 0.1 s, plus the tracker's lag, with margin)
**latches** the admittance (:attr:`LateralAdmittance.fault`): it brakes within ``max_accel``,
holds its offset and the loop reports a force fault, which retracts the bur along the drill's
axis.  :meth:`LateralAdmittance.reset` clears it (a new attempt).

**The jerk felt is an alarm**: an offset in bone above ``escape_offset`` (0.15 mm: the bone
has moved the bur that far, which ordinary drilling's lateral force, taken out by the
baseline, never does; a jerk's wall force builds it within ~5 ms of engaging, 5–15 ms before
the tracker shows the jaw's motion) sets :attr:`LateralAdmittance.alarm` (not latched) — the
loop reports it as a force fault, so the supervisor retracts at once, at the escape profile
(:mod:`robot.escape`), while the admittance follows on: every millisecond in bone is sideways
travel (issue 14).  **Alerted** from the alarm until the bur is out of bone, the deadband
scales with the engaged depth the loop estimates (its served depth, on a retract the depth
along the retract's axis): ``max(alert_deadband, deadband · min(1, d / full_engagement))`` —
the wall's side-cutting force (7.8 N/mm engaged in the error model) drops below the 3 N
deadband under ~0.4 mm, so a bur being lifted out of a moving jaw would stop following for its
last 0.4 mm and the bone would slide by (the remaining sideways travel of issue 14's jerks).
``full_engagement`` 0.8 mm (side-cutting there ~6 N, twice the deadband); ``alert_deadband``
1 N (2σ of the monitor's filtered noise per axis: noise may move the alerted bur by a few
µm, and only while it is already escaping).  Alerted, the observer also has a
**hysteresis**: once engaged it follows on while the force stays above ``release_force`` (1 N,
the same 2σ), its excess over the deadband then negative (the bur slows, it does not stop).
Following a jerk the force settles at the deadband (above), so any overshoot of the bur dipped
it below, the observer restarted from rest and the bur braked while the jaw ran on — a
relaxation cycle (the fault campaign's jerk 97 of 220: the bur's speed rang 10 ↔ 120 mm/s
against the jaw's steady 65 mm/s, 0.51 mm sideways; with the hysteresis 0.27 mm).  Ordinary
drilling is never alerted: its deadband stays 3 N, both ways.

**A stop brakes the admittance's velocity** within ``max_accel`` as the arm's own stop
(:func:`robot.safe_motion.stop_velocity`) brakes the arm, and the offset does not grow while
the arm does not follow (anti-windup).  It was zeroed at once: one tick of a failed solve
mid-jerk threw the following speed away and the bur re-ramped from rest.

Simplifications (named): the force is taken as the wall's alone (a lateral force of another
origin — a collision above the bone — is yielded to as well while the tip is below the
surface); one gain in every direction across the drill; the axial force is left to the force
monitor (a retract).  Units: N, m, s.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable

import numpy as np

from planning.errors import InputError
from planning.se3 import Array
from robot.admittance_params import AdmittanceParams


class LateralAdmittance:
    """The admittance's state (module docstring): :attr:`offset` [m] and :attr:`velocity`
    [m/s], both in ``base`` across the drill."""

    def __init__(self, params: AdmittanceParams | None = None) -> None:
        self.params = params or AdmittanceParams()
        self.offset = np.zeros(3)
        self.velocity = np.zeros(3)
        self.engaged = False  # the force above the deadband at the last update
        self.baseline = np.zeros(3)  # ordinary drilling's lateral force [N, base]
        self.peak_offset = 0.0  # the largest offset so far [m]
        #: latched: an offset the tracker did not confirm (module docstring); cleared by reset
        self.fault: str | None = None
        self._unconfirmed = 0.0  # time the offset has stayed above confirm_offset [s]
        #: the bone felt moving sideways under the bur: the offset above ``escape_offset`` in
        #: bone (not latched: the loop escapes, the admittance follows on meanwhile)
        self.alarm: str | None = None
        #: alerted by an alarm until out of bone: the deadband scales with the engaged depth
        self.alerted = False
        #: the observer (module docstring): the jaw's lateral velocity estimate [m/s, base]
        self.jaw_velocity = np.zeros(3)
        #: ∫ velocity dt: the bur's commanded lateral travel [m, base], as floats (the tick)
        self._travel: tuple[float, float, float] = (0.0, 0.0, 0.0)
        n = max(1, round(self.params.loop_delay / 1e-3))
        self._history: deque[tuple[float, float, float]] = deque(maxlen=n + 1)
        self._jaw_prev: tuple[float, float, float] | None = None

    @property
    def active(self) -> bool:
        """Any offset or velocity to apply."""
        return bool(np.any(self.offset) or np.any(self.velocity))

    def reset(self) -> None:
        """Back to rest (a new attempt)."""
        self.offset[:] = 0.0
        self.velocity[:] = 0.0
        self.baseline[:] = 0.0
        self.engaged = False
        self.fault = self.alarm = None
        self.alerted = False
        self._unconfirmed = 0.0
        self.jaw_velocity[:] = 0.0
        self._travel = (0.0, 0.0, 0.0)
        self._history.clear()
        self._jaw_prev = None

    def deadband(self, depth: float | None) -> float:
        """The deadband [N] now: ``deadband``, or alerted (module docstring) that scaled by the
        engaged ``depth`` [m] over ``full_engagement``, never below ``alert_deadband``."""
        p = self.params
        if not self.alerted or depth is None or not math.isfinite(depth):
            return p.deadband
        share = min(max(depth, 0.0) / p.full_engagement, 1.0)
        return max(p.alert_deadband, min(p.deadband, p.deadband * share))

    def update(
        self,
        force: Array,
        z_drill: Array,
        in_bone: bool,
        dt: float,
        following: bool = True,
        depth: float | None = None,
    ) -> Array:
        """One tick: ``force`` the tared lateral force on the bur [N, base] (the sensor's),
        ``z_drill`` the drill's axis (unit, base), ``in_bone`` the tip below the surface,
        ``following``: the arm follows the offset (its last command was the QP's; a plain stop
        or a failed solve does not: then the velocity brakes within ``max_accel`` and the
        offset does not grow — anti-windup, or a resume would jump by what the stopped arm
        never followed),
        ``depth`` the bur's engaged depth [m] as the loop estimates it (the alerted deadband);
        returns the offset [m, base].

        Raises:
            InputError: ``dt`` not a finite value > 0.
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise InputError(field="dt", value=dt, expected="a finite period > 0 s")
        p = self.params  # per tick in floats (1 kHz, 3-vectors); the state kept as arrays
        zx, zy, zz = np.asarray(z_drill, dtype=float).tolist()
        zn = math.sqrt(zx * zx + zy * zy + zz * zz)
        zx, zy, zz = zx / zn, zy / zn, zz / zn

        def across(x: float, y: float, w: float) -> tuple[float, float, float]:
            d = x * zx + y * zy + w * zz
            return x - d * zx, y - d * zy, w - d * zz

        fx, fy, fz = across(*np.asarray(force, dtype=float).tolist())
        bx, by, bz = self.baseline.tolist()
        cx = cy = cz = 0.0  # the commanded velocity
        was, self.engaged = self.engaged, False
        if in_bone and self.fault is None:
            dx, dy, dz = fx - bx, fy - by, fz - bz
            n = math.sqrt(dx * dx + dy * dy + dz * dz)
            db = self.deadband(depth)
            # alerted (the bone felt moving), the observer once engaged follows on down to
            # release_force (module docstring)
            on = min(p.release_force, db) if was and self.alerted and p.observer else db
            if n > on:
                self.engaged = True
                if p.observer:
                    cx, cy, cz = self._observed(dx, dy, dz, n - db, depth, dt, across)
                else:
                    k = min((n - db) / p.damping, p.max_speed) / n
                    cx, cy, cz = dx * k, dy * k, dz * k
        if not self.engaged:  # the wall's position unknown: the observer starts afresh
            self.jaw_velocity[:] = 0.0
            self._jaw_prev = None
        if not self.engaged and self.fault is None:  # ordinary drilling's: the slow baseline
            g = min(1.0, dt / p.baseline_time)
            bx, by, bz = across(bx + (fx - bx) * g, by + (fy - by) * g, bz + (fz - bz) * g)
            self.baseline = np.array((bx, by, bz))
        vx, vy, vz = self.velocity.tolist()
        if not following:  # the arm is stopping: v brakes as it does, the offset holds
            cx = cy = cz = 0.0
        dx, dy, dz = cx - vx, cy - vy, cz - vz
        step = p.max_accel * dt
        ndv = math.sqrt(dx * dx + dy * dy + dz * dz)
        k = 1.0 if ndv <= step else step / ndv
        vx, vy, vz = across(vx + dx * k, vy + dy * k, vz + dz * k)
        ox, oy, oz = self.offset.tolist()
        if following:  # anti-windup: what the stopped arm does not follow is not added
            ox, oy, oz = across(ox + vx * dt, oy + vy * dt, oz + vz * dt)
        n = math.sqrt(ox * ox + oy * oy + oz * oz)
        if n > p.max_offset:  # the bound: no farther, and no faster outward
            k = p.max_offset / n
            ox, oy, oz = ox * k, oy * k, oz * k
            out = (vx * ox + vy * oy + vz * oz) / p.max_offset
            if out > 0.0:
                k = out / p.max_offset
                vx, vy, vz = vx - k * ox, vy - k * oy, vz - k * oz
        self._unconfirmed = self._unconfirmed + dt if n > p.confirm_offset else 0.0
        if self.fault is None and self._unconfirmed > p.confirm_time:
            self.fault = (
                f"lateral admittance: {n * 1e3:.2f} mm sideways for {self._unconfirmed:.2f} s "
                f"that the tracker did not show (limit {p.confirm_offset * 1e3:.2f} mm, "
                f"{p.confirm_time:.2f} s)"
            )
        self.alarm = None
        self.alerted = self.alerted and in_bone
        if in_bone and n > p.escape_offset:
            self.alerted = True
            self.alarm = (
                f"lateral admittance: the bone moving sideways under the bur ({n * 1e3:.2f} mm "
                f"> {p.escape_offset * 1e3:.2f} mm followed)"
            )
        if not in_bone:  # release the offset: the target's own reference takes over
            n = math.sqrt(ox * ox + oy * oy + oz * oz)
            r = p.release_speed * dt
            k = 0.0 if n <= r else 1.0 - r / n
            ox, oy, oz = ox * k, oy * k, oz * k
        self.velocity = np.array((vx, vy, vz))
        self.offset = np.array((ox, oy, oz))
        tx, ty, tz = self._travel
        self._travel = (tx + vx * dt, ty + vy * dt, tz + vz * dt)
        self._history.append(self._travel)
        self.peak_offset = max(self.peak_offset, math.sqrt(ox * ox + oy * oy + oz * oz))
        return self.offset

    def _observed(
        self,
        dx: float,
        dy: float,
        dz: float,
        excess: float,
        depth: float | None,
        dt: float,
        across: Callable[[float, float, float], tuple[float, float, float]],
    ) -> tuple[float, float, float]:
        """The observer's command (module docstring, the law): ``d*`` the force above the
        baseline [N], ``excess`` its magnitude above the deadband [N]; returns the commanded
        velocity [m/s, base], at most ``max_speed``."""
        p = self.params
        k = p.stated_stiffness(depth)
        tau = p.loop_delay
        s = excess / math.sqrt(dx * dx + dy * dy + dz * dz)
        ex, ey, ez = dx * s, dy * s, dz * s  # the force above the deadband [N]
        tx, ty, tz = self._travel  # the bur's commanded travel now
        hx, hy, hz = self._history[0] if self._history else (tx, ty, tz)  # ~τ ago
        # the wall (the jaw) where the force felt now says it was τ ago
        jx, jy, jz = hx + ex / k, hy + ey / k, hz + ez / k
        wx, wy, wz = self.jaw_velocity.tolist()
        if self._jaw_prev is not None:
            g = dt / (p.observer_time + dt)
            px, py, pz = self._jaw_prev
            wx += g * ((jx - px) / dt - wx)
            wy += g * ((jy - py) / dt - wy)
            wz += g * ((jz - pz) / dt - wz)
            wx, wy, wz = across(wx, wy, wz)
        self._jaw_prev = (jx, jy, jz)
        self.jaw_velocity = np.array((wx, wy, wz))
        # the force predicted now: less the bur's own travel since, plus the jaw's over τ
        fx = ex + k * (hx - tx + tau * wx)
        fy = ey + k * (hy - ty + tau * wy)
        fz = ez + k * (hz - tz + tau * wz)
        b = k * tau / p.correction_ratio  # the correction's damping [N·s/m]
        cx, cy, cz = wx + fx / b, wy + fy / b, wz + fz / b
        n = math.sqrt(cx * cx + cy * cy + cz * cz)
        if n > p.max_speed:
            s = p.max_speed / n
            cx, cy, cz = cx * s, cy * s, cz * s
        return cx, cy, cz

    def consume(self, displacement: Array) -> float:
        """Take the target's own lateral ``displacement`` [m, base] this tick off the offset,
        in the offset's direction and never past zero (module docstring, 3); returns what
        was taken [m]."""
        n = float(np.linalg.norm(self.offset))
        if n <= 0.0:
            return 0.0
        u = self.offset / n
        s = float(np.asarray(displacement, dtype=float) @ u)
        if s <= 0.0:
            return 0.0
        s = min(s, n)
        self.offset = self.offset - s * u
        return s


__all__ = ["AdmittanceParams", "LateralAdmittance"]
