"""The lateral admittance's parameters (:class:`AdmittanceParams`), their defaults and where
each comes from; the law they parametrise is :mod:`robot.lateral_admittance`'s.

The baseline takes out the crest's skid (the error model's 3 N on the bur entering a sloped crest, built up over the bur's 50 ms
engagement) and the sensor's drift (0.02 N/s); a jerk's wall force rises within a few
milliseconds, far faster than its 0.2 s.  The deadband (3 N) is above what is left of
ordinary drilling: the sensor's vibration noise (1 N rms per axis while cutting, 0.5 N after
the monitor's 4-sample mean: 3 N is 6σ) and the crest's rise and fall against the baseline's
lag: in ordinary drilling the bur does not move the entry (checked on the ordinary
campaign's accuracy).  The damping (30 N·s/m) makes the bur follow a jerk's 80 mm/s peak
(issue 14) at ``deadband + 80 mm/s × damping`` = 3 + 2.4 = 5.4 N above the baseline, below the
wall's side-cutting force from 0.7 mm of engagement on (the error model's 7.8 N/mm: 11.7 N at
the fault campaign's 1.5 mm onset depth): the wall holds, the bur yields; nearer the surface
the wall is cut before it can drag the bur (what remains, README).  ``max_speed`` 120 mm/s is 1.5× that
peak; ``max_accel`` 20 m/s² is above the lateral tip acceleration the arm can give, so the
QP's joint limits, not this filter, bound the arm: at the fault campaign's drilling pose the
joints' sum ``Σ_i |u·J_i| a_max,i`` (:class:`robot.sim.excursion_bound.ArmReach`) is
10.5–18 m/s² across the drill, and the QP gave the tip 14–27 m/s² sideways under a jerk.  (It
was 10 m/s², taken from the joints' 10 rad/s² at ~0.5 m reach: the filter then bound the bur's
start — 10 mm/s more per ms while a 1.7 mm jerk ran at 70 mm/s — and the jerk of the fault
campaign's scenario 152 of 220 went 0.55 mm sideways, its physics bound 0.18 mm; at 20 m/s²
0.44 mm.  Measured, not smooth in it: 15 m/s² gave 0.64 mm there, a solver fault's stop
zeroing the admittance's velocity mid-jerk.)

Units: N, m, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from planning.errors import InputError


@dataclass(frozen=True)
class AdmittanceParams:
    """The admittance's parameters (module docstring): ``deadband`` [N], ``damping``
    [N·s/m], ``max_speed`` [m/s], ``max_accel`` [m/s²], ``release_speed`` [m/s] (the offset's
    return out of bone), ``surface_margin`` [m]: the tip counts as in bone from this far above
    the estimated surface (the served depth's error: never off while the bur may be in);
    ``baseline_time`` [s]; ``max_offset`` [m], ``confirm_offset`` [m] and ``confirm_time``
    [s]: the bound and the tracker's confirmation; ``escape_offset`` [m]: the offset in bone
    that raises :attr:`LateralAdmittance.alarm`; ``alert_deadband`` [N] and
    ``full_engagement`` [m]: the deadband of the alerted admittance; ``observer`` the
    observer's law (off: the plain ``damping`` law), ``wall_stiffness`` [N/m per m engaged],
    ``bur_stiffness`` [N/m], ``stated_depth`` [m], ``loop_delay`` [s], ``observer_time`` [s]
    and ``correction_ratio`` (the correction's (k/b_c)·τ, < π/2): the law (module
    docstring); ``release_force`` [N]: the alerted observer's hysteresis (module docstring)."""

    deadband: float = 3.0
    damping: float = 30.0
    max_speed: float = 0.12
    max_accel: float = 20.0
    release_speed: float = 0.01
    surface_margin: float = 5e-4
    baseline_time: float = 0.2
    max_offset: float = 3e-3
    confirm_offset: float = 5e-4
    confirm_time: float = 0.25
    escape_offset: float = 1.5e-4
    alert_deadband: float = 1.0
    full_engagement: float = 8e-4
    observer: bool = True
    wall_stiffness: float = 5.6e7
    bur_stiffness: float = 1.4e5
    stated_depth: float = 1.5e-3
    loop_delay: float = 3e-3
    observer_time: float = 3e-3
    correction_ratio: float = 1.0
    release_force: float = 1.0

    def __post_init__(self) -> None:
        for name in ("deadband", "damping", "max_speed", "max_accel", "release_speed",
                     "surface_margin", "baseline_time", "max_offset", "confirm_offset",
                     "confirm_time", "escape_offset", "alert_deadband",
                     "full_engagement", "wall_stiffness", "bur_stiffness", "stated_depth",
                     "loop_delay", "observer_time", "correction_ratio",
                     "release_force"):  # fmt: skip
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise InputError(field=f"AdmittanceParams.{name}", value=v, expected="a number")
            if not (math.isfinite(v) and v > 0.0):
                raise InputError(
                    field=f"AdmittanceParams.{name}", value=v, expected="a finite value > 0"
                )
        for name in ("confirm_offset", "escape_offset"):
            if getattr(self, name) >= self.max_offset:
                raise InputError(
                    field=f"AdmittanceParams.{name}",
                    value=getattr(self, name),
                    expected=f"< max_offset ({self.max_offset:g} m)",
                )
        if not isinstance(self.observer, bool):
            raise InputError(
                field="AdmittanceParams.observer", value=self.observer, expected="a bool"
            )
        if self.correction_ratio >= math.pi / 2.0:
            raise InputError(
                field="AdmittanceParams.correction_ratio",
                value=self.correction_ratio,
                expected="< π/2 (the delayed loop's stability bound, module docstring)",
            )

    def stated_stiffness(self, depth: float | None) -> float:
        """The wall's stated lateral stiffness [N/m] at the engaged ``depth`` [m] (None: the
        ``stated_depth``; never below ``full_engagement``): ``wall_stiffness × d`` in series
        with ``bur_stiffness`` — a stated figure from configuration, not the truth."""
        d = self.stated_depth if depth is None or not math.isfinite(depth) else depth
        k_wall = self.wall_stiffness * max(d, self.full_engagement)
        return k_wall * self.bur_stiffness / (k_wall + self.bur_stiffness)


__all__ = ["AdmittanceParams"]
