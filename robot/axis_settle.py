"""Whether a tracked axis has settled: the count of consecutive consistent frames.

After tracking was lost (a dropout, a re-registration, a restarted filter) the first frames
back are the least trustworthy: an α-β filter restarting takes its velocity from two frames
(in the fault campaign 8 mm/s and 1.6 rad/s from 0.3 mm of noise), and the tracker may still
be re-identifying a marker.  :class:`SettleCounter` counts the frames over which the axis
stayed consistent — its origin moved by at most ``lateral`` across and ``along`` along the
previous frame's axis and its direction turned by at most ``angle`` — and starts afresh on a
frame without both markers, a restarted filter or an inconsistent frame.  The drilling loop
trusts tracking again only once the count reaches its ``settle_frames``
(:class:`robot.loop.DrillLoop`, through :class:`TrustGate`).  Units: m, rad.
"""

from __future__ import annotations

import math

import numpy as np

from planning.errors import InputError
from planning.se3 import Array


class SettleCounter:
    """Consecutive consistent frames of an axis (module docstring)."""

    def __init__(self, lateral: float, along: float, angle: float) -> None:
        self.lateral, self.along, self.angle = float(lateral), float(along), float(angle)
        self.count = 0
        self._ref: Array | None = None

    def reset(self) -> None:
        """Start afresh (no reference frame)."""
        self.count, self._ref = 0, None

    def update(self, T_base_path: Array | None, restarted: bool = False) -> int:
        """One frame: the axis it gives (4×4; ``None``: a marker missing), ``restarted``: the
        estimate started afresh on this frame.  Returns the count."""
        if T_base_path is None:
            self.reset()
            return 0
        ref, self._ref = self._ref, np.asarray(T_base_path, dtype=float)
        if ref is None or restarted:
            self.count = 0
            return 0
        T = self._ref
        d = ref[:3, :3].T @ (T[:3, 3] - ref[:3, 3])
        cos = float(np.clip(ref[:3, 2] @ T[:3, 2], -1.0, 1.0))
        ok = (
            math.hypot(d[0], d[1]) <= self.lateral
            and abs(d[2]) <= self.along
            and math.acos(cos) <= self.angle
        )
        self.count = self.count + 1 if ok else 0
        return self.count


class TrustGate:
    """Whether the loop trusts the tracked axis this tick: both markers no older than the
    stale limit and the monitors ok (*trusted*), and, once it was not, again only after the
    source reports ``settle_frames`` consistent frames (*settled*); *fresh* = both.

    Raises:
        InputError: ``settle_frames`` not an integer 1–100.
    """

    def __init__(self, settle_frames: int = 6) -> None:
        if isinstance(settle_frames, bool) or not (
            isinstance(settle_frames, int) and 1 <= settle_frames <= 100
        ):
            raise InputError(
                field="settle_frames", value=settle_frames, expected="an integer 1–100"
            )
        self.settle_frames = settle_frames
        self._need_settle = False  # tracking was untrusted: wait for settle_frames

    def update(self, trusted: bool, settled_frames: int) -> tuple[bool, bool]:
        """One tick: returns ``(fresh, settled)``."""
        if not trusted:
            self._need_settle = True
        elif self._need_settle and settled_frames >= self.settle_frames:
            self._need_settle = False
        settled = not self._need_settle
        return trusted and settled, settled


__all__ = ["SettleCounter", "TrustGate"]
