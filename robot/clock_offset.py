"""The camera–robot clock offset, estimated from the tool's motion seen both ways.

An unsynchronised camera stamps its frames on its own clock: a frame exposed at robot time
``t`` carries ``t + δ``, and the robot pairs it with the joints it logged at ``t + δ``.  While
the arm moves, the optical tip of such a frame (``T_base_cam · T_cam_tool · p_tool,tip``) then
lags the kinematic tip at its stamp by ``δ · v``.  :func:`estimate_clock_offset` finds the
``δ`` that best aligns the optical tips with the kinematic tip path logged at the control rate:

    δ̂ = argmin_δ Σ_k | p_opt,k − p_kin(s_k − δ) − c(s_k) |²

with ``c`` the optical − kinematic correction, a constant fitted for each ``δ`` (the arm's
model error changes by micrometres over an approach; a drift term would absorb the offset
itself: under a constant acceleration ``δ · v(t)`` is linear in time).  Only a change of
velocity makes ``δ`` observable — a start and stop, as an approach has.
A grid over ``±max_offset`` is refined by a parabola through the best three points; the
standard error comes from the cost's curvature and the residual.  It needs motion: with the
arm still every ``δ`` fits alike (``observable`` is False below ``min_speed``).  Units: m, s.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from planning.errors import InputError, ShapeError
from planning.se3 import Array


class ClockOffsetEstimate(NamedTuple):
    """``offset`` [s] (camera stamp − robot time), its standard error [s], the fit's residual
    RMS [m], the frames used, the mean tip speed over them [m/s], and whether the motion made
    the offset observable."""

    offset: float
    sigma: float
    residual_rms: float
    frames: int
    speed: float
    observable: bool

    def to_dict(self) -> dict[str, float | int | bool]:
        """File units: ms, mm, mm/s."""
        return {
            "offset_ms": self.offset * 1e3,
            "sigma_ms": self.sigma * 1e3,
            "residual_rms_mm": self.residual_rms * 1e3,
            "frames": self.frames,
            "speed_mm_s": self.speed * 1e3,
            "observable": self.observable,
        }


def _interp(times: Array, points: Array, t: Array) -> Array:
    return np.stack([np.interp(t, times, points[:, i]) for i in range(3)], axis=1)


def _cost(stamps: Array, p_opt: Array, times: Array, p_kin: Array, delta: float) -> float:
    r = p_opt - _interp(times, p_kin, stamps - delta)
    e = r - r.mean(axis=0)
    return float(np.sum(e * e))


def estimate_clock_offset(
    stamps: ArrayLike,
    p_optical: ArrayLike,
    joint_times: ArrayLike,
    p_kinematic: ArrayLike,
    *,
    max_offset: float = 0.02,
    step: float = 2.5e-4,
    min_speed: float = 5e-3,
) -> ClockOffsetEstimate:
    """The clock offset (module docstring) from frames stamped ``stamps`` (N,) [s] with
    optical tips ``p_optical`` (N, 3) [m, base] and the kinematic tip ``p_kinematic`` (M, 3)
    [m, base] logged at ``joint_times`` (M,) [s], increasing.

    Raises:
        ShapeError: mismatched shapes.
        InputError: fewer than 10 frames inside the joint log, a bad search range.
    """
    s = np.asarray(stamps, dtype=float).reshape(-1)
    P = np.asarray(p_optical, dtype=float)
    tj = np.asarray(joint_times, dtype=float).reshape(-1)
    K = np.asarray(p_kinematic, dtype=float)
    if P.shape != (len(s), 3) or K.shape != (len(tj), 3):
        raise ShapeError(
            field="p_optical/p_kinematic", value=f"{P.shape} / {K.shape}",
            expected=f"({len(s)}, 3) / ({len(tj)}, 3)",
        )  # fmt: skip
    if not (math.isfinite(max_offset) and max_offset > 0 and 0 < step < max_offset):
        raise InputError(
            field="max_offset/step", value=(max_offset, step), expected="0 < step < max_offset"
        )
    inside = (s - max_offset >= tj[0]) & (s + max_offset <= tj[-1]) if len(tj) else s < -np.inf
    s, P = s[inside], P[inside]
    if len(s) < 10:
        raise InputError(field="frames", value=len(s), expected="≥ 10 frames inside the joint log")
    grid = np.arange(-max_offset, max_offset + step / 2, step)
    costs = np.array([_cost(s, P, tj, K, d) for d in grid])
    k = int(np.clip(np.argmin(costs), 1, len(grid) - 2))
    c0, c1, c2 = costs[k - 1 : k + 2]
    curv = (c0 - 2 * c1 + c2) / (step * step)
    offset = float(grid[k])
    if curv > 0:
        offset += float(np.clip(0.5 * step * (c0 - c2) / (c0 - 2 * c1 + c2), -step, step))
    best = _cost(s, P, tj, K, offset)
    dof = max(3 * len(s) - 4, 1)
    var = best / dof
    sigma = math.sqrt(2.0 * var / curv) if curv > 0 else math.inf
    v = np.diff(_interp(tj, K, s), axis=0) / np.maximum(np.diff(s), 1e-9)[:, None]
    speed = float(np.mean(np.linalg.norm(v, axis=1))) if len(v) else 0.0
    return ClockOffsetEstimate(
        offset, sigma, math.sqrt(best / len(s)), len(s), speed,
        speed >= min_speed and math.isfinite(sigma),
    )  # fmt: skip


__all__ = ["ClockOffsetEstimate", "estimate_clock_offset"]
