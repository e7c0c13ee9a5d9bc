"""A simulated surgeon's hand drilling freehand under navigation (paper IV, "path tracking").

The hand sees only what the navigation display shows — the *tracked* guidance of each
camera frame (tip and drill axis relative to the planned path, :mod:`navigation.guidance.guide`)
— never the truth, and moves the handpiece like a person does:

* **reaction delay** ``τ`` (≈ 150–250 ms): a displayed frame influences the hand ``τ``
  after it was shown; the display itself lags the capture by the tracker's latency;
* **visual feedback without double counting** — a frame captured at ``t_k`` says where
  the planned entry and axis are *relative to where the hand itself was at t_k*
  (proprioception): ``E_k = p(t_k) − R_cam_path · tip_seen``, ``A_k`` likewise; the hand
  keeps this internal model ``Ê, Â`` and commands poses relative to it, so the loop is
  stable for any delay;
* **reading the display** — ``Ê, Â`` average the frames over ~0.25 s (nobody follows a
  48 Hz jitter, and averaging in the hand's own space does not lag its motion);
  corrections below a dead band are not made;
* **limited bandwidth** — the hand follows its commanded pose as a critically damped
  second-order system of natural frequency 1–2 Hz (``p̈ = ω²(r − p) − 2ζω ṗ``, likewise for
  the orientation with the rotation vector of ``R_ref Rᵀ``);
* **physiological tremor** — band-limited (8–12 Hz) noise, ≈ 0.1–0.2 mm RMS, and angular
  tremor; **drift** — an Ornstein–Uhlenbeck wander (≈ 0.1–0.5 mm over seconds, seconds of
  correlation); both are added to the handpiece's true pose and corrected only through the
  feedback, like any other error.

Phases (:class:`Phase`): rest → approach (to a point above the entry, coarse alignment,
speed-limited reach) → entry (down to hover just above the entry) → align (pivot the drill
onto the planned axis about its tip) → drill (push along the planned axis at ~1 mm/s,
slowing near the end, pausing while the tip is off track, stopping when the display says
the planned depth is reached) → dwell → retract → done.  With invalid guidance (tracking
lost, stale poses) the hand holds still and the feed stops.

Units: metres, radians, seconds; poses in the camera frame at the jaw's rest pose (the
session adds the jaw's motion).
"""

from __future__ import annotations

import enum
import math
from collections import deque
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy.signal import butter, lfilter, sosfilt

from navigation.guidance.guide import Guidance
from navigation.sim.hand_config import HandConfig
from planning import se3
from planning.errors import InputError
from planning.se3 import Array, exp_so3, log_so3


class Phase(str, enum.Enum):
    """What the hand is doing."""

    REST = "rest"
    APPROACH = "approach"
    ENTRY = "entry"
    ALIGN = "align"
    DRILL = "drill"
    DWELL = "dwell"
    RETRACT = "retract"
    DONE = "done"


class _Seen(NamedTuple):
    """One displayed frame waiting for the reaction delay."""

    t_capture: float
    t_act: float
    valid: bool
    tip: Array | None  # tip in path [m]
    axis: Array | None  # drill axis in path
    R_cam_path: Array | None
    p_hand: Array  # where the hand was at capture (proprioception), cam
    R_hand: Array


def _toward(z_from: Array, z_to: Array) -> Array:
    """Smallest rotation vector turning unit vector ``z_from`` onto ``z_to``."""
    c = np.cross(z_from, z_to)
    s = float(np.linalg.norm(c))
    ang = math.atan2(s, float(z_from @ z_to))
    return c / s * ang if s > 1e-12 else np.zeros(3)


def _limit(v: Array, max_norm: float) -> Array:
    n = float(np.linalg.norm(v))
    return v if n <= max_norm else v * (max_norm / n)


class SimulatedHand:
    """The hand holding the handpiece (module docstring).

    Parameters
    ----------
    T_cam_tip0: the drill tip's initial pose [m] (rest camera frame, z along the drill).
    planned_depth: the planned drilling depth [m] (what the depth gauge counts to).
    config: the surgeon model.
    rng: seeds tremor and drift.
    dt: integration step [s] (e.g. 1/240 s).
    duration: longest session [s] the tremor and drift are generated for.
    """

    def __init__(
        self,
        T_cam_tip0: ArrayLike,
        planned_depth: float,
        config: HandConfig | None = None,
        rng: np.random.Generator | None = None,
        dt: float = 1.0 / 240.0,
        duration: float = 60.0,
    ) -> None:
        T0 = se3.validate_transform(T_cam_tip0, "T_cam_tip0")
        if not (math.isfinite(planned_depth) and 0 < planned_depth < 0.05):
            raise InputError(field="planned_depth", value=planned_depth, expected="0–50 mm in m")
        if not (math.isfinite(dt) and 0 < dt <= 0.01):
            raise InputError(field="dt", value=dt, expected="0 < dt ≤ 10 ms")
        if not (math.isfinite(duration) and 0 < duration <= 600):
            raise InputError(field="duration", value=duration, expected="0–600 s")
        self.config = config or HandConfig()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.dt = float(dt)
        self.depth = float(planned_depth)
        self.p = T0[:3, 3].copy()
        self.R = T0[:3, :3].copy()
        self.v = np.zeros(3)
        self.w = np.zeros(3)
        self.r = self.p.copy()  # commanded position
        self.R_ref = self.R.copy()  # commanded orientation
        self.r_goal = self.p.copy()  # where the reach is heading (rate-limited into r)
        self.R_goal = self.R.copy()
        self.phase = Phase.REST
        self.phase_start = 0.0
        self.phase_log: list[tuple[float, Phase]] = [(0.0, Phase.REST)]
        self.t = 0.0
        self._settled_since: float | None = None
        self._queue: deque[_Seen] = deque()
        self._E: Array | None = None  # the planned entry in hand space (internal model)
        self._A: Array | None = None  # the planned axis in hand space
        self._t_seen: float | None = None
        self._valid = False
        self._feeding = False
        self._feed = self.config.feed_rate
        self._retracted = 0.0
        self._retract_total = 0.0
        self._n = 0
        self._noise(math.ceil(duration / self.dt) + 2)

    # --- disturbances -----------------------------------------------------------------

    def _noise(self, n: int) -> None:
        c, dt = self.config, self.dt
        fs = 1.0 / dt
        lo, hi = c.tremor_band
        hi = min(hi, 0.45 * fs)
        sos = butter(4, [lo, hi], btype="bandpass", fs=fs, output="sos")
        warm = int(2.0 * fs)  # let the filter settle

        def tremor(rms: float) -> Array:
            x = sosfilt(sos, self.rng.standard_normal((n + warm, 3)), axis=0)[warm:]
            return x * (rms / math.sqrt(float(np.mean(np.sum(x**2, axis=1)))))

        def drift(rms: float) -> Array:
            # Ornstein-Uhlenbeck, x_k = a x_(k-1) + e_k, starting near the hand's intent
            a = math.exp(-dt / c.drift_time)
            sigma = rms / math.sqrt(3.0)
            e = self.rng.standard_normal((n, 3)) * sigma * math.sqrt(1 - a * a)
            e[0] = self.rng.standard_normal(3) * sigma * 0.3
            return lfilter([1.0], [1.0, -a], e, axis=0)

        self._dp = tremor(c.tremor_rms) + drift(c.drift_rms)
        self._dth = tremor(c.angular_tremor_rms) + drift(c.angular_drift_rms)

    def _k(self, t: float) -> int:
        return min(max(round(t / self.dt), 0), len(self._dp) - 1)

    def T_cam_tip(self, t: float | None = None) -> Array:
        """The TRUE handpiece tip pose: the hand's current pose plus the tremor and drift
        sample of time ``t`` [s] (default: now) — call it at the current time (rest camera
        frame)."""
        k = self._k(self.t if t is None else t)
        T = np.eye(4)
        T[:3, :3] = exp_so3(self._dth[k]) @ self.R
        T[:3, 3] = self.p + self._dp[k]
        return T

    @property
    def done(self) -> bool:
        return self.phase is Phase.DONE

    # --- perception -----------------------------------------------------------------------

    def see(
        self,
        t_capture: float,
        t_display: float,
        guidance: Guidance,
        R_cam_path: ArrayLike | None,
    ) -> None:
        """A frame captured at ``t_capture`` is shown at ``t_display`` [s] with ``guidance``
        (:class:`~navigation.guidance.guide.Guidance`) and the tracked orientation of the planned
        path in ``cam`` (how screen directions map to hand motions; ``None`` without the
        patient marker).  It acts after the reaction delay."""
        if not isinstance(guidance, Guidance):
            raise InputError(field="guidance", value=type(guidance).__name__, expected="a Guidance")
        valid = guidance.valid and guidance.T_path_tip is not None and R_cam_path is not None
        T = guidance.T_path_tip
        self._queue.append(
            _Seen(
                float(t_capture),
                float(t_display) + self.config.reaction_delay,
                bool(valid),
                None if not valid else T[:3, 3].copy(),
                None if not valid else T[:3, 2].copy(),
                None if not valid else np.asarray(R_cam_path, float)[:3, :3].copy(),
                self.p.copy(),
                self.R.copy(),
            )
        )

    def _perceive(self, s: _Seen) -> None:
        """Update the hand's internal model of where the planned entry ``Ê`` and axis ``Â``
        are in its own (proprioceptive) space from one displayed frame, then decide.

        A frame says "the entry is ``−tip`` away from the drill, along the path axes seen
        on screen": ``E_k = p(t_k) − R_cam_path · tip``, ``A_k = exp(R_cam_path · δ) ·
        z_drill(t_k)`` with ``δ`` the rotation turning the seen drill axis onto the path's.
        Averaging ``E_k`` / ``A_k`` (time constant ``visual_smoothing``) reads the jittery
        display without lagging behind the hand's own motion."""
        c = self.config
        if not s.valid or s.tip is None or s.axis is None or s.R_cam_path is None:
            if self._valid:  # tracking just lost: stop pushing and hold where the hand is
                self.r = self.p.copy()
                self.r_goal = self.r.copy()
                self.R_goal = self.R_ref.copy()
            self._valid = False
            self._feeding = False
            self._E = self._A = None
            return
        E_k = s.p_hand - s.R_cam_path @ s.tip
        A_k = exp_so3(s.R_cam_path @ _toward(s.axis, np.array([0.0, 0.0, 1.0]))) @ s.R_hand[:, 2]
        if self._E is None or self._A is None or self._t_seen is None:
            self._E, self._A = E_k, A_k
        else:
            a = 1.0 - math.exp(-max(s.t_capture - self._t_seen, 0.0) / c.visual_smoothing)
            self._E = self._E + a * (E_k - self._E)
            A = self._A + a * (A_k - self._A)
            self._A = A / np.linalg.norm(A)
        self._t_seen = s.t_capture
        self._valid = True
        self._decide(s.p_hand, s.R_hand)

    def perceived(
        self, p_hand: Array | None = None, R_hand: Array | None = None
    ) -> tuple[float, float, float] | None:
        """The display as the surgeon reads it, ``(lateral, depth, angle)`` [m, m, rad], for
        the hand at ``p_hand`` / ``R_hand`` (default: now); ``None`` without guidance."""
        if self._E is None or self._A is None:
            return None
        p = self.p if p_hand is None else p_hand
        R = self.R if R_hand is None else R_hand
        e = p - self._E
        depth = float(e @ self._A)
        lateral = float(np.linalg.norm(e - depth * self._A))
        return lateral, depth, se3.angle_between(R[:, 2], self._A)

    # --- decisions --------------------------------------------------------------------------

    def _set_phase(self, phase: Phase) -> None:
        self.phase = phase
        self.phase_start = self.t
        self.phase_log.append((self.t, phase))
        self._settled_since = None

    def _settled(self, ok: bool) -> bool:
        if not ok:
            self._settled_since = None
            return False
        if self._settled_since is None:
            self._settled_since = self.t
        return self.t - self._settled_since >= self.config.settle_time

    def _decide(self, p_k: Array, R_k: Array) -> None:
        """The phase logic on the display as read for the frame captured with the hand at
        ``p_k`` / ``R_k``: new commands and transitions."""
        c = self.config
        E, A = self._E, self._A
        seen = self.perceived(p_k, R_k)
        if E is None or A is None or seen is None:
            return
        lateral, depth, angle = seen
        if angle >= c.angle_deadband and self.phase in (
            Phase.APPROACH, Phase.ENTRY, Phase.ALIGN, Phase.DRILL
        ):  # fmt: skip
            self.R_goal = exp_so3(_toward(self.R[:, 2], A)) @ self.R
            if self.phase is Phase.DRILL:
                self.R_ref = self.R_goal.copy()
        if self.phase is Phase.APPROACH:
            self.r_goal = E - c.approach_height * A
            if self._settled(float(np.linalg.norm(p_k - self.r_goal)) < 1.0e-3
                             and angle < math.radians(3.0)):  # fmt: skip
                self._set_phase(Phase.ENTRY)
        elif self.phase in (Phase.ENTRY, Phase.ALIGN):
            self.r_goal = E - c.hover * A
            dist = float(np.linalg.norm(p_k - self.r_goal))
            timeout = self.t - self.phase_start > c.phase_timeout
            if self.phase is Phase.ENTRY and (self._settled(dist < 0.5e-3) or timeout):
                self._set_phase(Phase.ALIGN)
            elif self.phase is Phase.ALIGN:
                ok = lateral < c.align_lateral and abs(depth + c.hover) < 0.5e-3
                if self._settled(ok and angle < c.align_angle) or timeout:
                    self._set_phase(Phase.DRILL)
        elif self.phase is Phase.DRILL:
            if depth >= self.depth - c.stop_margin:  # the gauge says: depth reached
                self.r = self.p.copy()  # stop pushing here
                self.r_goal = self.r.copy()
                self._feeding = False
                self._set_phase(Phase.DWELL)
                return
            if lateral >= c.deadband:  # steer the push back onto the planned axis
                d = self.r - E
                self.r = E + (d @ A) * A
            self._feeding = lateral <= c.lateral_tolerance and angle <= c.angle_tolerance
            remaining = self.depth - depth
            self._feed = c.slow_feed_rate if remaining <= c.slow_zone else c.feed_rate

    # --- time --------------------------------------------------------------------------------

    def step(self) -> None:
        """Advance by ``dt``: act on the frames whose reaction delay has passed, update the
        command of the phase, integrate the hand's dynamics."""
        c, dt = self.config, self.dt
        while self._queue and self._queue[0].t_act <= self.t:
            self._perceive(self._queue.popleft())
        if self.phase is Phase.REST and self.t >= c.rest_time:
            self._set_phase(Phase.APPROACH)
        elif self.phase is Phase.DWELL and self.t - self.phase_start >= c.dwell_time:
            seen = self.perceived()
            depth = self.depth if seen is None else seen[1]
            self._retract_total = max(depth, 0.0) + c.retract_height  # out of the hole
            self._set_phase(Phase.RETRACT)
        if self.phase in (Phase.APPROACH, Phase.ENTRY, Phase.ALIGN):
            speed = c.approach_speed if self.phase is Phase.APPROACH else c.approach_speed / 3
            self.r = self.r + _limit(self.r_goal - self.r, speed * dt)
            dR = log_so3(self.R_goal @ self.R_ref.T)
            self.R_ref = exp_so3(_limit(dR, c.approach_rate * dt)) @ self.R_ref
        elif self.phase is Phase.DRILL and self._feeding and self._valid and self._A is not None:
            self.r = self.r + self._feed * dt * self._A
        elif self.phase is Phase.RETRACT:
            axis = self.R[:, 2] if self._A is None else self._A
            step = c.retract_speed * dt
            self.r = self.r - step * axis
            self._retracted += step
            if self._retracted >= self._retract_total:
                self._set_phase(Phase.DONE)
        # second-order response of the hand (semi-implicit Euler)
        wn = 2 * math.pi * c.bandwidth_hz
        acc = wn * wn * (self.r - self.p) - 2 * c.damping * wn * self.v
        self.v = self.v + acc * dt
        self.p = self.p + self.v * dt
        alpha = wn * wn * log_so3(self.R_ref @ self.R.T) - 2 * c.damping * wn * self.w
        self.w = self.w + alpha * dt
        self.R = exp_so3(self.w * dt) @ self.R
        self._n += 1
        self.t = self._n * dt


__all__ = ["HandConfig", "Phase", "SimulatedHand", "exp_so3", "log_so3"]
