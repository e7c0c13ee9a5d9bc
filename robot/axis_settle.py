"""Whether a tracked axis has settled: the count of consecutive consistent frames.

After tracking was lost (a dropout, a re-registration, a restarted filter) the first frames
back are the least trustworthy: an α-β filter restarting takes its velocity from two frames
(in the fault campaign 8 mm/s and 1.6 rad/s from 0.3 mm of noise), and the tracker may still
be re-identifying a marker.  :class:`SettleCounter` counts the frames over which the axis
stayed consistent — its origin moved by at most ``lateral`` across and ``along`` along the
previous frame's axis and its direction turned by at most ``angle`` — and starts afresh on a
frame without both markers, a restarted filter or an inconsistent frame.  The drilling loop
trusts tracking again only once the count reaches its ``settle_frames``
(:class:`robot.loop.DrillLoop`).  Units: m, rad.
"""

from __future__ import annotations

import math

import numpy as np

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


__all__ = ["SettleCounter"]
