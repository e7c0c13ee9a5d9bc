"""The tracking mode's configuration and motion prediction
(:mod:`navigation.tracking.windowed`): :class:`WindowConfig`, an option of
:class:`~navigation.tracking.tracker.TrackerConfig` (``windows``), and
:func:`predict_poses`, each tracked marker's pose at the next frame's time at constant
velocity from its last two poses (where its windows go).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from navigation.tracking.pose_refine import cayley_batch
from planning.errors import InputError
from planning.se3 import Array


@dataclass(frozen=True)
class WindowConfig:
    """The tracking mode (:mod:`navigation.tracking.windowed`), an option of
    :class:`~navigation.tracking.tracker.TrackerConfig` (``windows``).

    enabled: track in windows (on by default, for live use); off: every frame is searched
        in full (the acquisition alone).
    full_every: a full-frame search every this many frames even while every marker is
        tracked, to acquire markers entering the view (12: 0.25 s at 48 Hz).
    speed_m_s: the largest speed [m/s] of a marker *not* predicted by its constant
        velocity (0.5 m/s: a quick hand; the identification's ``prior_speed_m_s``).
    angular_speed_rad_s: the same for its rotation [rad/s] (180°/s).
    blob_px: a spot's largest radius above threshold [px] (the simulated LED spot is
        ``f·0.8 mm/Z`` blurred by 0.8 px: ≈ 4 px at 0.35 m; 8 px leaves room).
    match_px: an LED takes a spot within this distance [px] of its prediction shifted by
        its marker's median offset (the residual of the rotation not predicted; two spots
        that close to one prediction are ambiguous, and the LED takes neither).
    max_age_s: a marker is tracked in windows while its last pose is at most this old
        [s]; older, it waits for a full search.
    """

    enabled: bool = True
    full_every: int = 12
    speed_m_s: float = 0.5
    angular_speed_rad_s: float = math.pi
    blob_px: float = 8.0
    match_px: float = 3.0
    max_age_s: float = 0.1

    def __post_init__(self) -> None:
        if not (isinstance(self.full_every, int) and self.full_every >= 1):
            raise InputError(
                field="WindowConfig.full_every", value=self.full_every, expected="an integer ≥ 1"
            )
        for name in ("speed_m_s", "angular_speed_rad_s", "blob_px", "match_px", "max_age_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(
                    field=f"WindowConfig.{name}", value=v, expected="a finite value ≥ 0"
                )
        if self.match_px <= 0 or self.blob_px <= 0:
            raise InputError(
                field="WindowConfig.match_px/blob_px",
                value=(self.match_px, self.blob_px),
                expected="> 0 [px]",
            )


def predict_poses(T_last: Array, t_last: Array, T_prev: Array, t_prev: Array, t: float) -> Array:
    """Poses (M, 4, 4) at time ``t`` [s] of markers last seen at ``T_last`` (M, 4, 4) at
    ``t_last`` (M,), at constant velocity from ``T_prev`` (M, 4, 4) at ``t_prev`` (M,)
    where that is earlier (``t_prev`` NaN or not earlier: the last pose is kept).

    The rotation goes on by the last step ``ΔR = R_last R_prevᵀ`` scaled to the time
    ahead, ``s = (t − t_last)/(t_last − t_prev)``: ``R = cay(s w) R_last`` with ``w`` the
    axis·sin θ of ΔR (the Cayley map, exactly orthonormal; equal to ``ΔR^s`` to second
    order in the frame-to-frame rotation, a few degrees at most).  It places the windows
    only: every pose is fitted on the frame's points."""
    span = t_last - t_prev
    s = np.where(span > 0, (t - t_last) / np.where(span > 0, span, 1.0), 0.0)  # NaN → 0
    out = T_last.copy()
    out[:, :3, :3], out[:, :3, 3] = extrapolate(T_last, T_prev, s)
    return out


def extrapolate(T_last: Array, T_prev: Array, s: Array) -> tuple[Array, Array]:
    """The rotations (M, 3, 3) and translations (M, 3) of :func:`predict_poses` for the
    time-ahead ratios ``s`` (M,) (0: the last pose kept)."""
    Rl = T_last[:, :3, :3]
    D = Rl @ T_prev[:, :3, :3].transpose(0, 2, 1)
    w = D[:, _VEE_ROW, _VEE_COL] - D[:, _VEE_COL, _VEE_ROW]  # 2 sin θ axis (A = D − Dᵀ)
    w *= (0.5 * s)[:, None]  # axis · s sin θ
    tl = T_last[:, :3, 3]
    t = tl - T_prev[:, :3, 3]
    t *= s[:, None]
    t += tl
    return cayley_batch(w) @ Rl, t


_VEE_ROW = np.array([2, 0, 1])
_VEE_COL = np.array([1, 2, 0])


__all__ = ["WindowConfig", "extrapolate", "predict_poses"]
