"""Axis-alignment task: the drill axis parallel to the planned axis (2 DOF, roll free).

With ``z_t`` the tip's z axis (the drill, pointing into bone) and ``z_p`` the planned axis, both
in ``base``, let ``s = z_p × z_t``, ``c = z_p · z_t``, ``σ = ‖s‖`` and ``θ = atan2(σ, c)`` (the
guidance "angle", DESIGN.md: acos(z_tip · z_path)).  The error is the rotation vector that
turns ``z_p`` into ``z_t``, expressed in the path's tangent plane:

    r = (θ/σ) s ,      e = [x_pᵀ r, y_pᵀ r]          [rad],   ‖e‖ = θ

``r ⊥ z_p``, so two components carry it all and a rotation about the drill axis (roll) leaves
``e`` unchanged — the roll stays free for the posture task.  Unlike the sine error ``z_t × z_p``
it has a single zero (aligned), not a false one at anti-alignment, and ``‖e‖`` is the angle.

Jacobian: with ``ż_t = ω × z_t`` one finds ``θ̇ = ŝᵀω`` and

    ṙ = M ω ,   M = ((1 − k c)/σ²) s sᵀ + k (c I − z_t z_pᵀ) ,   k = θ/σ

so ``J = [x_pᵀ; y_pᵀ] M J_ang`` (``J_ang``: angular rows of the LOCAL_WORLD_ALIGNED tip
Jacobian).  A planned axis turning at ω (patient motion, :attr:`PathTarget.w_f`) adds the
feed-forward ``[x_pᵀ; y_pᵀ] ω``.  For σ → 0, ``k → 1`` and ``M → c I − z_t z_pᵀ`` (used below σ = 1e-9).  Within
0.1 rad of anti-alignment the terms are evaluated at σ = sin 0.1 to stay bounded.
"""

from __future__ import annotations

import math

import numpy as np

from planning.se3 import Array
from robot.model import RobotModel
from robot.target import PathTarget
from robot.tasks.base import Task

_SMALL = 1e-9
_SIGMA_FLIP = math.sin(0.1)


def axis_error_terms(
    z_t: tuple[float, float, float],
    z_p: tuple[float, float, float],
    x_p: tuple[float, float, float],
    y_p: tuple[float, float, float],
) -> tuple[float, float, list[float], float]:
    """``(e_x, e_y, PM, θ)`` of the module docstring, in plain floats.

    ``z_t``, ``z_p`` unit vectors; ``x_p``, ``y_p`` complete ``z_p`` to a right-handed frame.
    ``PM`` is the 2×3 matrix ``[x_pᵀ; y_pᵀ] M`` flattened row-major, so that
    ``J = PM @ J_ang``.  Scalar arithmetic: on 3-vectors numpy's per-call cost dominates.
    """
    ax, ay, az = z_p
    bx, by, bz = z_t
    sx, sy, sz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    c = ax * bx + ay * by + az * bz
    sigma = math.sqrt(sx * sx + sy * sy + sz * sz)
    theta = math.atan2(sigma, c)
    if c < 0.0 and sigma < _SIGMA_FLIP:
        # near anti-alignment the rotation axis is ill-defined and k = θ/σ blows up: keep the
        # axis (x_p if undefined) but evaluate with σ = sin 0.1 — a bounded, still
        # angle-reducing error field in this corner (the supervisor never drills there)
        if sigma < _SMALL:
            sx, sy, sz = x_p
            sigma = 1.0
        f = _SIGMA_FLIP / sigma
        sx, sy, sz, sigma = sx * f, sy * f, sz * f, _SIGMA_FLIP
    if sigma < _SMALL:
        k, a = 1.0, 0.0
    else:
        k = theta / sigma
        a = (1.0 - k * c) / (sigma * sigma)
    out: list[float] = []
    es: list[float] = []
    for px, py, pz in (x_p, y_p):
        ps = px * sx + py * sy + pz * sz
        pz_t = px * bx + py * by + pz * bz
        f, g = a * ps, k * pz_t
        kc = k * c
        out += (
            f * sx + kc * px - g * ax,
            f * sy + kc * py - g * ay,
            f * sz + kc * pz - g * az,
        )
        es.append(k * ps)
    return es[0], es[1], out, theta


class AxisAlignmentTask(Task):
    """Drill axis (tip z) parallel to ``target.z``.  Default weight 3e3 per rad² (1 cost unit
    per ≈ 1°, against the lateral task's 1 per mm: the clinical targets' ratio is 0.2 mm to
    0.4°), high enough that the posture task biases the angle by < 0.002°."""

    name = "axis_alignment"

    def __init__(
        self,
        target: PathTarget,
        gain: float = 20.0,
        weight: float = 3e3,
        max_rate: float | None = 0.5,
    ) -> None:
        super().__init__(2, gain, weight, max_rate)
        self.target = target
        self._PM = np.zeros((2, 3))

    def _terms(self, model: RobotModel) -> tuple[float, float, list[float], float]:
        t = self.target
        return axis_error_terms(tuple(model.R_tip[:, 2].tolist()), t.z_f, t.x_f, t.y_f)

    def angle(self, model: RobotModel) -> float:
        """Angle [rad] between the drill and the planned axis."""
        return self._terms(model)[3]

    def error(self, model: RobotModel) -> Array:
        ex, ey, _, _ = self._terms(model)
        return np.array([ex, ey])

    def jacobian(self, model: RobotModel) -> Array:
        _, _, PM, _ = self._terms(model)
        return np.array(PM).reshape(2, 3) @ model.J_ang

    def reference_rate(self, model: RobotModel) -> Array | None:
        return np.array(self._feedforward())

    def _feedforward(self) -> tuple[float, float]:
        """``[x_pᵀ; y_pᵀ] ω``: a planned axis turning at ω (small-angle: ṙ ≈ −ω⊥)."""
        t = self.target
        wx, wy, wz = t.w_f
        x, y = t.x_f, t.y_f
        return x[0] * wx + x[1] * wy + x[2] * wz, y[0] * wx + y[1] * wy + y[2] * wz

    def fill(self, model: RobotModel, J_out: Array, r_out: Array) -> None:
        ex, ey, PM, _ = self._terms(model)
        self._PM.flat = PM
        np.dot(self._PM, model.J_ang, out=J_out)
        self._put_rate2(r_out, ex, ey, *self._feedforward())
