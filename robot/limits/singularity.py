"""Singularity guard: slow the arm, then hold it, as the drill task nears a singularity.

Every tick the guard measures the smallest singular value ``σ`` of the drill task's
Jacobian — the tip's linear rows and the two angular rows across the drill axis (the roll
about the axis is free, so it does not count):

    A = [J_lin; x_tᵀ J_ang; y_tᵀ J_ang]      (5 × nv),   σ = √λ_min(A Aᵀ)

with ``x_t``, ``y_t`` the tip frame's x and y axes in ``base`` (the rows are m/rad and
rad/rad, as in :func:`robot.reach.check_reachable`'s ``min_sigma``).  It is a *soft* box on
the joint velocity, ``|dq_i| ≤ s(σ) · scale · v_max,i`` with

    s = 1                                   for σ ≥ sigma_slow,
    s = (σ − sigma_hold)/(sigma_slow − sigma_hold)   in between,
    s = 0                                   for σ ≤ sigma_hold  (hold);

soft (:meth:`BoxLimit.hard_upper` is ``None``), so when the allowed speed drops faster than
the arm can decelerate, :func:`robot.limits.feasible_box` brakes each joint at its
acceleration limit instead of stepping the velocity.  Away from singularities (``s = 1``)
the box is unbounded and the QP is exactly the one without the guard.

Cost: the exact σ is recomputed only when it may be near ``sigma_slow``.  The task
Jacobian is Lipschitz in ``q``: per unit of joint ``i``'s motion each column ``a_j`` of ``A``
changes by at most ``√(4 r² + 8)`` (linear rows ``≤ 2 r`` with ``r`` a bound on the distance
from any joint to the tip — the sum of the chain's link offsets and the tip's; the two
angular rows ``≤ 2`` each: the joint axis and the tip's x/y axes turn at most at unit rate),
so ``‖ΔA‖₂ ≤ ‖ΔA‖_F ≤ L ‖Δq‖₁`` with ``L = √nv · √(4 r² + 8)``, and by Weyl's inequality
``σ(q) ≥ σ(q₀) − L Σ|Δq|`` along the way.  While that lower bound stays above ``sigma_slow``
the guard only accumulates ``Σ|Δq|`` (one numpy call a tick); below it, it recomputes.

The pre-motion check (:func:`robot.reach.check_reachable`, ``min_sigma = 0.05``) refuses
plans that pass near a singularity; this guard covers what happens while moving (patient
motion, a retract, a start the check did not see).  Defaults: slow below 0.04, hold below
0.015 (under the check's 0.05, so a plan the check accepts is never slowed by it).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg.lapack import dpotrf as _dpotrf
from scipy.linalg.lapack import dtrtri as _dtrtri

from planning.errors import InputError
from planning.se3 import Array
from robot.limits.base import BoxLimit
from robot.model import RobotModel

#: σ below which the guard starts slowing the arm (default) [m/rad].
SIGMA_SLOW = 0.04
#: σ at and below which it holds the arm (default) [m/rad].
SIGMA_HOLD = 0.015

_INF = 1e30


def lipschitz_bound(model: RobotModel) -> float:
    """``L`` of the module docstring [1/rad]: ``‖A(q') − A(q)‖₂ ≤ L ‖q' − q‖₁``."""
    pm = model.model
    r = sum(float(np.linalg.norm(pm.jointPlacements[j].translation)) for j in range(2, pm.njoints))
    for j in range(1, pm.njoints):  # a prismatic joint's travel lengthens the arm
        if pm.joints[j].shortname().startswith("JointModelP"):
            r += float(max(abs(model.q_min[j - 1]), abs(model.q_max[j - 1])))
    r += float(np.linalg.norm(pm.frames[model.frame_id(model.tip_frame)].placement.translation))
    r = max(r, 0.5)
    return math.sqrt(model.nv) * math.sqrt(4.0 * r * r + 8.0)


def task_sigma(model: RobotModel, above: float = 0.0) -> float:
    """Smallest singular value of the drill task's Jacobian at ``model``'s state (module
    docstring).

    With ``above`` > 0 the exact value is only computed when it may lie below ``above``:
    otherwise the lower bound ``1/√trace((A Aᵀ)⁻¹)`` (≥ σ/√5, from one Cholesky
    factorisation) is returned — the guard's fast path, ~¼ of an eigen-decomposition."""
    A = np.empty((5, model.nv))
    A[:3] = model.J_lin
    np.dot(model.R_tip[:, :2].T, model.J_ang, out=A[3:])
    M = A @ A.T
    if above > 0.0:
        L, info = _dpotrf(M, lower=1)
        if info == 0:
            Li, info = _dtrtri(L, lower=1)
            if info == 0:
                bound = 1.0 / math.sqrt(float(np.einsum("ij,ij->", Li, Li)))
                if bound >= above:
                    return bound
    lam = float(np.linalg.eigvalsh(M)[0])
    return math.sqrt(max(lam, 0.0))


class SingularityGuard(BoxLimit):
    """Velocity box scaled by the distance to a singularity (module docstring).

    Args:
        model: the arm (sizes and ``v_max``).
        sigma_slow: σ below which the arm is slowed [m/rad].
        sigma_hold: σ at which it is held [m/rad] (``0 ≤ sigma_hold < sigma_slow``).
        scale: the velocity scale of the QP's velocity limit (the box at ``s`` is
            ``s · scale · v_max``).

    Attributes: ``sigma`` (exact below ``sigma_slow``, a lower bound above it) and
    ``speed_scale`` of the last tick, ``evaluations`` (exact σ computations), ``min_sigma`` seen,
    ``slowed_ticks`` and ``held_ticks`` (counters), ``holding`` (the last tick held).
    """

    name = "singularity_guard"

    def __init__(
        self,
        model: RobotModel,
        sigma_slow: float = SIGMA_SLOW,
        sigma_hold: float = SIGMA_HOLD,
        scale: float = 1.0,
    ) -> None:
        super().__init__(model.nv)
        if not (math.isfinite(sigma_slow) and math.isfinite(sigma_hold)) or not (
            0.0 <= sigma_hold < sigma_slow
        ):
            raise InputError(
                field="SingularityGuard sigma_hold/sigma_slow",
                value=f"{sigma_hold}/{sigma_slow}",
                expected="0 ≤ sigma_hold < sigma_slow [m/rad]",
            )
        if not 0.0 < scale <= 1.0:
            raise InputError(field="SingularityGuard.scale", value=scale, expected="in (0, 1]")
        self.sigma_slow, self.sigma_hold = float(sigma_slow), float(sigma_hold)
        self._v = scale * np.asarray(model.v_max, dtype=float)
        self._U[:] = _INF
        self._free = True
        self.sigma = math.inf
        self.min_sigma = math.inf
        self.speed_scale = 1.0
        self.slowed_ticks = 0
        self.held_ticks = 0
        self.evaluations = 0  # exact σ computations (the rest were skipped: the bound held)
        self._sigma0 = -math.inf  # σ at the last evaluation ...
        self._q0 = np.zeros(self.nv)  # ... the configuration then ...
        self._travel = 0.0  # ... and Σ|Δq| since [rad]
        self._L = math.inf

    @property
    def holding(self) -> bool:
        """True when the last tick held the arm (σ ≤ ``sigma_hold``)."""
        return self.speed_scale == 0.0

    def _sigma(self, model: RobotModel) -> float:
        """σ, or a lower bound of it that is ≥ ``sigma_slow`` (module docstring)."""
        q = model.q
        self._travel += float(np.abs(q - self._q0).sum())
        self._q0[:] = q
        bound = self._sigma0 - self._L * self._travel
        if bound >= self.sigma_slow:
            return bound
        self.evaluations += 1
        self._L = lipschitz_bound(model)  # the tip may have been recalibrated (set_tip)
        sigma = task_sigma(model, above=self.sigma_slow)
        self._sigma0, self._travel = sigma, 0.0
        return sigma

    def upper(self, model: RobotModel, dt: float) -> Array:
        sigma = self._sigma(model)
        self.sigma = sigma
        self.min_sigma = min(self.min_sigma, sigma)
        U = self._U
        if sigma >= self.sigma_slow:
            self.speed_scale = 1.0
            if not self._free:
                U[:] = _INF
                self._free = True
            return U
        s = max(0.0, (sigma - self.sigma_hold) / (self.sigma_slow - self.sigma_hold))
        self.speed_scale = s
        if s == 0.0:
            self.held_ticks += 1
        else:
            self.slowed_ticks += 1
        np.multiply(self._v, s, out=U[0])
        U[1] = U[0]
        self._free = False
        return U
