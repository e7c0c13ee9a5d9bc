"""The simulated force/torque sensor between the flange and the handpiece.

Per control tick :meth:`SimForceSensor.sample` takes the TRUE force the bone exerts on the bur
(:class:`robot.sim.drilling_load.DrillingLoad`: thrust, the crest's lateral force, the
contact force of bone pushed onto the bur and the hole wall's side force), the TRUE flange and tip poses (PyBullet's link
frames) and the handpiece's weight, and makes the reading the sensor would give: the wrench
the handpiece exerts on the sensor, in the sensor (flange) frame,

    F_s = R_base_flangeᵀ (F_bone + m g) + bias + noise,
    τ_s = r_tip × F_bone,s + r_com × (m g)_s + noise,

sampled at ``rate`` and delivered ``latency`` later (:meth:`SimForceSensor.read`, the product's
:class:`robot.force_monitor.ForceSource`).  The product (:class:`robot.force_monitor.ForceMonitor`)
only ever sees these readings.

Parameters and their sources (:class:`ForceSensorSpec`): an ATI Mini45 (SI-290-10
calibration: ±290 N in x/y, ±580 N in z; resolution ~1/8 N with its Net F/T box, which streams
up to 7 kHz) read at the loop's 1 kHz with 1 ms of latency; the bur's vibration while it spins
adds noise far above the gauge's (assumed 0.5 N rms, 1 N rms while cutting bone); a bias of up
to ±2 N per axis that drifts 0.02 N/s (temperature; assumed, removed by the tare); a 0.35 kg
handpiece (a surgical contra-angle with its motor) with its centre of mass 60 mm past the
flange.  Simplifications (named): white noise (no resonance of the handpiece), the force
quasi-static (no inertial load of the arm's acceleration), the sensor rigid.  Units: N, N·m, s.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planning.errors import InputError
from planning.se3 import Array
from robot.force_monitor import ForceSource, WrenchReading

GRAVITY = np.array([0.0, 0.0, -9.81])  # [m/s²] in base (the world frame)


@dataclass(frozen=True)
class ForceSensorSpec:
    """The sensor's parameters (module docstring): ``rate`` [Hz], ``latency`` [s],
    ``noise`` [N] rms per axis (at rest, the bur spinning), ``cutting_noise`` [N] rms while
    the bur cuts, ``torque_noise`` [N·m] rms, ``bias`` [N] largest offset per axis (drawn),
    ``drift`` [N/s] (a random walk's rate), ``tool_mass`` [kg], ``tool_com`` [m] along the
    flange's z."""

    rate: float = 1000.0
    latency: float = 1e-3
    noise: float = 0.5
    cutting_noise: float = 1.0
    torque_noise: float = 0.01
    bias: float = 2.0
    drift: float = 0.02
    tool_mass: float = 0.35
    tool_com: float = 0.06

    def __post_init__(self) -> None:
        for name in ("rate", "latency", "noise", "cutting_noise", "torque_noise", "bias",
                     "drift", "tool_mass", "tool_com"):  # fmt: skip
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise InputError(field=f"ForceSensorSpec.{name}", value=v, expected="≥ 0")
        if not 1.0 <= self.rate <= 10000.0:
            raise InputError(field="ForceSensorSpec.rate", value=self.rate, expected="1–10000 Hz")


#: What the sensor samples: the TRUE force on the bur [N, base], the TRUE flange pose (4×4),
#: the TRUE tip [m, base] and whether the bur is in bone.
Probe = Callable[[], tuple[Array, Array, Array, bool]]


class SimForceSensor(ForceSource):
    """The simulated sensor (module docstring), seeded by ``seed``.  With a ``probe`` every
    :meth:`read` first samples the truth now (the loop reads once per tick, after the drilling
    load was applied); without, the caller feeds :meth:`sample`."""

    def __init__(
        self, spec: ForceSensorSpec | None = None, seed: int = 0, probe: Probe | None = None
    ) -> None:
        self.probe = probe
        self.spec = s = spec or ForceSensorSpec()
        self._rng = np.random.default_rng([seed, 0xF7])
        self.bias = self._rng.uniform(-s.bias, s.bias, size=3)
        self._queue: deque[tuple[float, WrenchReading]] = deque()
        self._latest: WrenchReading | None = None
        self._next = -math.inf
        self._t_last = None

    @property
    def period(self) -> float:
        return 1.0 / self.spec.rate

    def sample(
        self, t: float, F_base: Array, T_base_flange: Array, p_base_tip: Array, cutting: bool
    ) -> None:
        """Sample at ``t`` [s] (when one is due): ``F_base`` the TRUE force [N] of bone on the
        bur in base, the TRUE flange pose and tip position; ``cutting``: the bur in bone (the
        larger vibration noise)."""
        s = self.spec
        if self._t_last is not None and s.drift > 0:
            dt = max(t - self._t_last, 0.0)
            self.bias = self.bias + self._rng.normal(0.0, s.drift * math.sqrt(dt), size=3)
        self._t_last = t
        if t + 1e-9 < self._next:
            return
        self._next = max(self._next + self.period, t) if math.isfinite(self._next) else t
        R = T_base_flange[:3, :3]
        W = s.tool_mass * GRAVITY
        F_bone = R.T @ np.asarray(F_base, dtype=float)
        r_tip = R.T @ (np.asarray(p_base_tip, dtype=float) - T_base_flange[:3, 3])
        r_com = np.array([0.0, 0.0, s.tool_com])
        F = F_bone + R.T @ W
        tau = np.cross(r_tip, F_bone) + np.cross(r_com, R.T @ W)
        sigma = s.cutting_noise if cutting else s.noise
        F = F + self.bias + self._rng.normal(0.0, sigma, size=3)
        tau = tau + self._rng.normal(0.0, s.torque_noise, size=3)
        self._queue.append((t + s.latency, WrenchReading(float(t), F, tau)))

    def read(self, t: float) -> WrenchReading | None:
        """The latest reading delivered by ``t`` [s]."""
        if self.probe is not None:
            self.sample(t, *self.probe())
        while self._queue and self._queue[0][0] <= t + 1e-9:
            self._latest = self._queue.popleft()[1]
        return self._latest


__all__ = ["GRAVITY", "ForceSensorSpec", "SimForceSensor"]
