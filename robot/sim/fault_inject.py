"""The fault campaign's faults: seeded scenarios and their injection into a closed-loop trial.

:data:`FAULTS` are the fault classes of issue 14's campaign, each drawn by
:func:`draw_scenarios` with its parameters (SI units inside; a parameter's key names the unit
it is reported in) and started by :func:`inject` once the bur is in bone:

- ``camera_bump`` — the camera's TRUE pose steps (``angle_deg`` about a random axis,
  ``shift_mm`` in a random direction);
- ``deviation`` — the tracked axis jumps ``shift_mm`` sideways (a wrong estimate);
- ``axial_jerk`` — the jaw jerks ``shift_mm`` along the drilling axis, onto the drill, in
  ``duration`` s (80 mm/s peak at most);
- ``jerk`` — the jaw jerks ``shift_mm`` in any direction: ``polar_deg`` from the drill's
  direction into bone (180: onto the drill), ``azimuth_deg`` about it, 80 mm/s peak at most;
- ``solver`` — ``ticks`` failed QP solves in a row;
- ``dropout`` — both markers occluded for ``duration`` s (50 ms–2 s);
- ``missed_frame`` — one frame of both markers lost (a blink);
- ``latency_spike`` — the camera's latency jumps to ``latency_ms`` (50–300 ms) for
  ``duration`` s (0.1–1 s): frames exposed meanwhile arrive that late;
- ``led_occlusion`` — ``leds`` (one or two of five) of one ``marker`` hidden for ``duration`` s;
- ``stray_burst`` — ``strays`` stray reflections in each image for ``duration`` s;
- ``bur_slip`` — the bur slips ``shift_mm`` (±0.3 mm, > 0 out of the chuck, deeper) in the
  chuck: the TRUE tip moves along the axis relative to the flange, which no kinematic or
  tool-marker signal sees (:attr:`robot.sim.closed_loop.ClosedLoopTrial.tip_slip`).

Units: m, rad, s inside.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from navigation.sim.freehand import Occlusion
from navigation.sim.jaw_motion import Jerk
from planning.errors import InputError
from planning.se3 import from_rotvec, invert
from robot.sim.closed_loop import ClosedLoopTrial

FAULTS = (
    "camera_bump", "deviation", "axial_jerk", "solver", "dropout", "missed_frame",
    "latency_spike", "led_occlusion", "stray_burst", "jerk", "bur_slip",
)  # fmt: skip
#: A jerk's peak speed [m/s] at most (issue 14: up to 80 mm/s).
JERK_PEAK = 0.08
#: How far the bur slips in the chuck [m].
SLIP = 0.3e-3
#: LEDs per marker of the scene (the design markers: five each).
_LEDS = 5


@dataclasses.dataclass(frozen=True)
class Scenario:
    """One fault: its kind, the trial's seed and the fault's parameters (SI units inside;
    ``params`` keys name their unit)."""

    index: int
    fault: str
    seed: int
    params: dict[str, Any]


def _jerk_duration(mm: float) -> float:
    """A jerk's duration [s] for ``mm`` so that its peak speed stays ≤ :data:`JERK_PEAK`
    (the ramp's peak is 1.6× the mean speed)."""
    return max(mm * 1e-3 / JERK_PEAK * 1.6, 0.03)


def _params(kind: str, rng: np.random.Generator) -> dict[str, Any]:
    u = rng.uniform
    if kind == "camera_bump":
        return {"angle_deg": float(u(0.05, 1.0)), "shift_mm": float(u(0.3, 5))}
    if kind == "deviation":
        return {"shift_mm": float(u(0.8, 5.0))}
    if kind == "axial_jerk":
        mm = float(u(1.0, 5.0))
        return {"shift_mm": mm, "duration": _jerk_duration(mm)}
    if kind == "jerk":
        mm = float(u(1.0, 5.0))
        polar = math.degrees(math.acos(float(u(-1.0, 1.0))))  # uniform on the sphere
        return {"shift_mm": mm, "duration": _jerk_duration(mm), "polar_deg": polar,
                "azimuth_deg": float(u(0.0, 360.0))}  # fmt: skip
    if kind == "solver":
        return {"ticks": float(rng.integers(1, 40))}
    if kind == "dropout":
        return {"duration": float(u(0.05, 2.0))}
    if kind == "latency_spike":
        return {"latency_ms": float(u(50.0, 300.0)), "duration": float(u(0.1, 1.0))}
    if kind == "led_occlusion":
        n = int(rng.integers(1, 3))
        leds = sorted(int(i) for i in rng.choice(_LEDS, n, replace=False))
        marker = ("tool", "patient")[int(rng.integers(0, 2))]
        return {"marker": marker, "leds": leds, "duration": float(u(0.1, 2.0))}
    if kind == "stray_burst":
        return {"strays": int(rng.integers(2, 13)), "duration": float(u(0.05, 1.0))}
    if kind == "bur_slip":
        return {"shift_mm": SLIP * 1e3 * (1.0 if rng.uniform() < 0.5 else -1.0)}
    return {}  # missed_frame


def draw_scenarios(n: int, seed: int, faults: tuple[str, ...] = FAULTS) -> list[Scenario]:
    """``n`` scenarios cycling through ``faults``, parameters drawn from ``seed``.

    Raises:
        InputError: an unknown fault or ``n`` < 1.
    """
    bad = [f for f in faults if f not in FAULTS]
    if bad or not faults:
        raise InputError(field="faults", value=bad or faults, expected=f"some of {FAULTS}")
    if not (isinstance(n, int) and n >= 1):
        raise InputError(field="trials", value=n, expected="an integer ≥ 1")
    out = []
    for i in range(n):
        rng = np.random.default_rng([seed, i])
        kind = faults[i % len(faults)]
        p = _params(kind, rng)
        out.append(Scenario(i, kind, int(rng.integers(0, 2**31)), p))
    return out


class _FailingSolve:
    def __init__(self, ctrl: Any) -> None:
        self.real, self.left = ctrl._osqp, 0

    def __call__(self) -> tuple[int, int, Any]:
        if self.left > 0:
            self.left -= 1
            return 3, 0, None  # primal infeasible
        return self.real()


class _Superposed:
    """A jaw motion plus a jerk (translations added; the base motion's rotation kept)."""

    def __init__(self, base: Any, jerk: Jerk) -> None:
        self.base, self.jerk = base, jerk

    def T_world_jaw(self, t: float) -> np.ndarray:
        T = np.array(self.base.T_world_jaw(t), dtype=float)
        T[:3, 3] += np.asarray(self.jerk.displacement) * self.jerk.ramp(t)
        return T

    def __getattr__(self, name: str) -> Any:
        return getattr(self.base, name)


Undo = tuple[float, Callable[[], None]]


def jerk_direction(sc: Scenario) -> np.ndarray | None:
    """A jerk's direction (unit) in the planned path frame (z into bone), ``None`` for a fault
    that does not move the jaw."""
    if sc.fault == "axial_jerk":  # onto the drill
        return np.array([0.0, 0.0, -1.0])
    if sc.fault != "jerk":
        return None
    th, ph = math.radians(sc.params["polar_deg"]), math.radians(sc.params["azimuth_deg"])
    return np.array([math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), math.cos(th)])


def _jerk(trial: ClosedLoopTrial, T_base_path: np.ndarray, d_path: np.ndarray, p: dict) -> None:
    world = trial.scene.world
    R_world_base = invert(world.layout.T_base_jaw)[:3, :3]  # base → the jaw's world
    disp = R_world_base @ (T_base_path[:3, :3] @ d_path) * p["shift_mm"] * 1e-3
    world.jaw_motion = _Superposed(world.jaw_motion, Jerk(world.t, disp, duration=p["duration"]))


def inject(
    trial: ClosedLoopTrial, sc: Scenario, T_base_path: np.ndarray, rng: np.random.Generator
) -> Undo | None:
    """Start the scenario's fault now (``T_base_path``: the TRUE planned axis); a fault that
    lasts returns ``(t_end, undo)``: the caller calls ``undo()`` at ``t_end`` [s]."""
    scene, p = trial.scene, sc.params
    feed, t = scene.feed, scene.world.t
    if sc.fault == "camera_bump":
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        shift = rng.normal(size=3)
        shift *= p["shift_mm"] * 1e-3 / np.linalg.norm(shift)
        T = scene.T_base_cam @ from_rotvec(axis * math.radians(p["angle_deg"]))
        T[:3, 3] += shift
        feed.T_cam_base = invert(T)
    elif sc.fault == "deviation":  # the tracked axis jumps sideways (a wrong estimate)
        chain = trial.tracked.chain
        chain.T_patient_path = chain.T_patient_path.copy()
        chain.T_patient_path[:3, 3] += chain.T_patient_path[:3, 0] * p["shift_mm"] * 1e-3
    elif sc.fault == "axial_jerk":  # the jaw jerks along the axis, onto the drill
        _jerk(trial, T_base_path, jerk_direction(sc), p)
    elif sc.fault == "jerk":
        _jerk(trial, T_base_path, jerk_direction(sc), p)
    elif sc.fault == "solver":
        ctrl = trial.loop.qp.controller
        flaky = _FailingSolve(ctrl)
        flaky.left = int(p["ticks"])
        ctrl._osqp = flaky
    elif sc.fault == "dropout":
        for role in ("tool", "patient"):
            feed.occlusions.append(Occlusion(t, t + p["duration"], role))
    elif sc.fault == "missed_frame":
        for role in ("tool", "patient"):
            feed.occlusions.append(Occlusion(t, t + feed.period, role))
    elif sc.fault == "led_occlusion":
        feed.occlusions.append(Occlusion(t, t + p["duration"], p["marker"], tuple(p["leds"])))
    elif sc.fault == "latency_spike":
        latency = feed.latency
        feed.latency = p["latency_ms"] * 1e-3

        def undo() -> None:
            feed.latency = latency

        return t + p["duration"], undo
    elif sc.fault == "stray_burst":
        strays = feed.stray
        feed.stray = int(p["strays"])

        def undo() -> None:
            feed.stray = strays

        return t + p["duration"], undo
    elif sc.fault == "bur_slip":
        trial.tip_slip = p["shift_mm"] * 1e-3
    return None


__all__ = ["FAULTS", "JERK_PEAK", "SLIP", "Scenario", "draw_scenarios", "inject", "jerk_direction"]
