"""The force/torque sensor at the flange as the physical check of depth and collision.

The optical depth estimate lags the patient by the tracker's latency and frame period: bone
jerked onto the bur is deep before the tracked axis shows it.  A force/torque sensor between
the flange and the handpiece feels it at once: the bur cuts bone only so fast, so bone pushed
onto it faster than the feed pushes back — the axial force rises.

:class:`ForceMonitor` sees only the sensor's readings (:class:`WrenchReading`, in the sensor
frame, through a :class:`ForceSource`) and the drill's axis in that frame from the arm's
kinematic model — never the simulation's truth.  Per control tick:

1. the reading less the **tare** (the bias and the handpiece's weight, averaged while the bur
   is in air: :meth:`ForceMonitor.tare` over the last ``tare_window`` readings, the loop does
   it while aligning above the entry);
2. a moving mean over ``window`` readings (the bur's vibration);
3. split along the drill axis ``z``: the **axial** force ``−F·z`` (bone pushing back on the
   bur, > 0) and the **lateral** force ``|F − (F·z) z|``;
4. the axial force's **rate** [N/s]: the slope of a least-squares line over the last
   ``rate_window`` readings.

Verdicts (:attr:`ForceMonitor.cause`): ``axial`` — the axial force above ``axial_limit`` (far
above the drilling thrust: the bone pushes the bur); ``advancing`` — the rate above
``rate_limit`` while the bur is in contact (the axial force above ``contact_force``): the bone
is coming onto the bur faster than the feed; ``lateral`` — the lateral force above
``lateral_limit`` (a collision, the bur levered in its hole).  The loop retracts along the
drill's axis on any of them while the bur is in bone, holds outside it.  A stale sensor
(no reading for ``stale_time``) is a fault too (``stale``).

Defaults and sources (:class:`ForceLimits`): the drilling thrust of osteotomy drilling is
~12–24 N (the error model's ``drill_thrust_n`` 15 N), the crest's lateral force ~3 N; the
limits sit at ~2× and ~4× of those.  The thrust's rise at the start of a hole (15 N over
0.5 mm at 6 mm/s, filtered by the bur's 50 ms engagement) stays below ~200 N/s, a jerk of the
bone at 1 m/s² pushes at thousands of N/s.  Units: N, N·m, s, m.
"""

from __future__ import annotations

import abc
import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from planning.errors import InputError
from planning.se3 import Array
from robot.monitors import Monitor, MonitorResult

#: The verdicts of :class:`ForceMonitor` (``None``: within the limits).
FORCE_CAUSES = ("axial", "advancing", "lateral", "stale")


class WrenchReading(NamedTuple):
    """One sample of the sensor: its time ``t`` [s] (the sample's, not its arrival), the force
    [N] and the torque [N·m] the handpiece exerts on the sensor, in the sensor frame."""

    t: float
    force: Array
    torque: Array


class ForceSource(abc.ABC):
    """Where the readings come from (a simulated sensor, a real sensor's driver thread)."""

    @abc.abstractmethod
    def read(self, t: float) -> WrenchReading | None:
        """The latest reading available at time ``t`` [s] (``None`` before any)."""

    @property
    @abc.abstractmethod
    def period(self) -> float:
        """The sample period [s]."""


def _pos(value: float, name: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise InputError(field=f"ForceLimits.{name}", value=value, expected="a finite value > 0")
    return v


@dataclass(frozen=True)
class ForceLimits:
    """The force monitor's limits (module docstring) [N, N/s, s].

    axial_limit: the axial force that retracts (2× the 15 N drilling thrust).
    rate_limit: the axial force's rate that retracts while in contact [N/s].
    contact_force: the axial force above which the bur counts as in contact [N].
    lateral_limit: the lateral force that retracts (collision; 4× the crest's 3 N).
    window: readings in the moving mean; rate_window: readings in the rate's fit;
    tare_window: readings averaged by a tare.  stale_time: no new reading this long is a fault.
    """

    axial_limit: float = 30.0
    rate_limit: float = 600.0
    contact_force: float = 3.0
    lateral_limit: float = 12.0
    window: int = 4
    rate_window: int = 12
    tare_window: int = 50
    stale_time: float = 0.01

    def __post_init__(self) -> None:
        for name in ("axial_limit", "rate_limit", "contact_force", "lateral_limit", "stale_time"):
            _pos(getattr(self, name), name)
        for name in ("window", "rate_window", "tare_window"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= (3 if name == "rate_window" else 1)):
                raise InputError(field=f"ForceLimits.{name}", value=v, expected="an integer ≥ 1")


class ForceMonitor(Monitor):
    """The flange's force/torque sensor against its limits (module docstring).

    Args:
        source: the sensor's readings.
        limits: the thresholds and windows.
    """

    name = "force"

    @property
    def signal(self) -> str:
        return "the flange's force/torque sensor"

    def __init__(self, source: ForceSource, limits: ForceLimits | None = None) -> None:
        super().__init__()
        self.source = source
        self.limits = limits or ForceLimits()
        L = self.limits
        # the raw readings as float triples (per-sample work in floats: 1 kHz, 3-vectors)
        self._raw: deque[tuple[float, float, float]] = deque(maxlen=max(L.tare_window, L.window))
        self._axial: deque[tuple[float, float]] = deque(maxlen=L.rate_window)
        self._last_t = -math.inf
        self._t0: float | None = None  # the first update's time
        self.bias = np.zeros(3)  # the tare [N] in the sensor frame
        self.tared = False
        self.axial = 0.0  # the last filtered axial force [N] (> 0: pushing the bur back)
        self.lateral = 0.0  # the last filtered lateral force [N]
        #: the last filtered, tared force's part across the drill [N, sensor frame]: the
        #: direction bone pushes the bur sideways (:mod:`robot.lateral_admittance` yields to it)
        self.lateral_vector = np.zeros(3)
        self.rate = 0.0  # the last axial force rate [N/s]
        self.cause: str | None = None  # the last verdict (FORCE_CAUSES) or None
        self.peak_axial = 0.0

    def _clear(self) -> None:
        self._raw.clear()
        self._axial.clear()
        self.cause = None

    def tare(self) -> bool:
        """Zero the sensor on the mean of the last ``tare_window`` raw readings (the bur in
        air, the arm still); False (the tare kept) with fewer than ``tare_window`` readings."""
        n = self.limits.tare_window
        if len(self._raw) < n:
            return False
        self.bias = np.mean(np.array(list(self._raw)[-n:]), axis=0)
        self.tared = True
        self._axial.clear()
        return True

    def update(self, t: float, z_sensor: Array) -> MonitorResult:
        """Read the sensor at ``t`` [s]; ``z_sensor``: the drill's axis (unit, into bone) in the
        sensor frame from the arm's model."""
        L = self.limits
        r = self.source.read(t)
        if self._t0 is None:
            self._t0 = float(t)
        age = t - (self._t0 if r is None else r.t)
        if age > L.stale_time:
            self.cause = "stale"
            return self._result(t, False, age, L.stale_time)
        if r is None:  # none yet, within the stale time of the start
            return self._result(t, True, 0.0, L.axial_limit)
        if r.t > self._last_t:  # a new sample
            self._last_t = r.t
            fx, fy, fz = np.asarray(r.force, dtype=float).tolist()
            raw = self._raw
            raw.append((fx, fy, fz))
            n = min(L.window, len(raw))
            sx = sy = sz = 0.0
            for k in range(len(raw) - n, len(raw)):
                x, y, w = raw[k]
                sx, sy, sz = sx + x, sy + y, sz + w
            bx, by, bz = self.bias
            fx, fy, fz = sx / n - bx, sy / n - by, sz / n - bz
            zx, zy, zz = np.asarray(z_sensor, dtype=float).tolist()
            a = -(fx * zx + fy * zy + fz * zz)
            lx, ly, lz = fx + a * zx, fy + a * zy, fz + a * zz
            self.axial = a
            self.lateral_vector = np.array((lx, ly, lz))
            self.lateral = math.sqrt(lx * lx + ly * ly + lz * lz)
            self._axial.append((r.t, a))
            self.rate = _slope(self._axial) if len(self._axial) == L.rate_window else 0.0
            self.peak_axial = max(self.peak_axial, self.axial)
        if not self.tared:  # not zeroed yet: nothing to judge
            self.cause = None
            return self._result(t, True, self.axial, L.axial_limit)
        if self.axial > L.axial_limit:
            self.cause = "axial"
        elif self.rate > L.rate_limit and self.axial > L.contact_force:
            self.cause = "advancing"
        elif self.lateral > L.lateral_limit:
            self.cause = "lateral"
        else:
            self.cause = None
        value, limit = {
            "advancing": (self.rate, L.rate_limit),
            "lateral": (self.lateral, L.lateral_limit),
        }.get(self.cause or "", (self.axial, L.axial_limit))
        return self._result(t, self.cause is None, value, limit)

    @property
    def verdict(self) -> str | None:
        """The failing verdict's text for the supervisor, or ``None`` when ok."""
        if self.cause is None:
            return None
        r = self.last
        unit = "N/s" if self.cause == "advancing" else ("s" if self.cause == "stale" else "N")
        v = f"{r.value:.1f} {unit} > {r.threshold:.1f} {unit}" if r is not None else ""
        what = {
            "axial": "axial force",
            "advancing": "bone advancing onto the bur (axial force rate)",
            "lateral": "lateral force (collision)",
            "stale": "no force reading",
        }[self.cause]
        return f"{what} {v}".strip()


def _slope(samples: deque[tuple[float, float]]) -> float:
    """The least-squares slope of ``(t, f)`` samples (in floats: a dozen samples per tick;
    the times taken from the first one's, for the sums' precision)."""
    n = len(samples)
    t0 = samples[0][0]
    st = sf = stt = stf = 0.0
    for t, f in samples:
        t -= t0
        st += t
        sf += f
        stt += t * t
        stf += t * f
    den = stt - st * st / n
    return 0.0 if den <= 1e-300 else (stf - st * sf / n) / den


__all__ = ["FORCE_CAUSES", "ForceLimits", "ForceMonitor", "ForceSource", "WrenchReading"]
