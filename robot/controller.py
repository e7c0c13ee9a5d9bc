"""QP task controller on one persistent OSQP solver (the design card's "QP task solver").

Every control tick, at the joint configuration ``q`` [rad]:

1. :meth:`RobotModel.update` — one Pinocchio pass (FK + joint Jacobians + frame placements);
2. each task writes its Jacobian and requested rate into rows of one preallocated stack, so
   the cost ``Σ ‖J dq + gain·e − ṙ‖²_W`` becomes ``½ dqᵀ P dq + gᵀ dq`` with
   ``P = Jᵀ W J``, ``g = Jᵀ W r`` (dense ``nv × nv``, upper triangle in CSC order);
3. box limits (joint position, velocity, acceleration) are intersected into
   ``lo ≤ dq ≤ hi`` — the identity block of ``A`` — and general limits (the depth stop)
   fill dense rows below it: ``A = [I; G]``, ``l = [lo; −∞]``, ``u = [hi; h]``;
4. the one ``osqp.OSQP`` object set up in ``__init__`` is updated **in place**
   (``update(Px=…, q=…, Ax=…, l=…, u=…)`` with the data arrays of the fixed sparsity
   pattern) and re-solved from the previous solution (warm start).

The result's ``dq`` [rad/s] is the velocity command for the next period ``dt``.  A failed
solve (infeasible bounds, OSQP not solved, non-finite output, any exception) never raises:
it returns ``dq = 0`` (hold) with ``ok=False`` and the fault named, and is logged.

OSQP's Python wrapper re-allocates on every call (clipping ``l``/``u``, building a namespace
of the info fields); for the ≤ 50 µs budget the hot path calls the wrapper's extension
object (``OSQP._solver``: ``update_data_vec``, ``update_data_mat``, ``solve``) with the same
arrays.  ``fast_path=False`` uses the public ``update``/``solve`` (same results).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import osqp
import scipy.sparse as sp
from osqp.interface import SolverStatus

from planning.errors import InputError
from planning.se3 import Array
from robot.limits import (
    BoxLimit,
    DepthStopLimit,
    JointAccelerationLimit,
    JointPositionLimit,
    JointVelocityLimit,
    Limit,
)
from robot.model import RobotModel
from robot.target import PathTarget
from robot.tasks import (
    AxisAlignmentTask,
    DampingTask,
    DepthTask,
    LateralTask,
    PostureTask,
    Task,
)

log = logging.getLogger(__name__)

#: OSQP settings of the controller (tuned for the 7-variable drill-axis QP at 1 kHz).
DEFAULT_OSQP_SETTINGS: dict[str, object] = {
    "eps_abs": 1e-6,
    "eps_rel": 1e-6,
    "max_iter": 400,
    "polishing": False,
    "warm_starting": True,
    "verbose": False,
    "check_termination": 5,
    # the damping task makes P positive definite: dual infeasibility is never genuine, and
    # the default 1e-4 flags the lightly weighted null-space directions (posture) falsely
    "eps_dual_inf": 1e-12,
    "adaptive_rho": True,
    "scaling": 10,
}

_INF = 1e30  # OSQP_INFTY
_STATUS = {
    int(v): k.removeprefix("OSQP_").lower().replace("_", " ")
    for k, v in SolverStatus.__members__.items()
}
_SOLVED_CODES = (int(SolverStatus.OSQP_SOLVED), int(SolverStatus.OSQP_SOLVED_INACCURATE))


def _status_text(code: int) -> str:
    """OSQP status text (``"solved"``, ``"primal infeasible"``, ...) of a status code."""
    return _STATUS.get(code, f"status {code}")


class ControlResult(NamedTuple):
    """One control tick.

    dq: joint velocity command [rad/s] (zeros on a fault: hold).
    ok: True when ``dq`` is the QP's solution.
    status: OSQP status text, or the fault kind (``"infeasible bounds"``, ``"exception"``...).
    fault: None, or a message naming the cause.
    iterations: ADMM iterations of the solve.
    solve_time: OSQP update + solve [s].
    tick_time: whole tick (model update + build + solve) [s].
    max_violation: largest constraint violation of ``dq`` (row units) after clipping.
    """

    dq: Array
    ok: bool
    status: str
    fault: str | None
    iterations: int
    solve_time: float
    tick_time: float
    max_violation: float


class QPController:
    """Weighted task QP over the joint velocity with hard limits (see the module docstring).

    Parameters
    ----------
    model: the arm model (its per-tick state is updated by :meth:`step`).
    tasks: the tasks (their ``dim`` must stay fixed).
    limits: box limits and general limits.
    dt: control period [s] (1 kHz by default).
    osqp_settings: overrides of :data:`DEFAULT_OSQP_SETTINGS`.
    fast_path: call OSQP's extension object directly in the hot loop (see above).
    """

    def __init__(
        self,
        model: RobotModel,
        tasks: Sequence[Task],
        limits: Sequence[Limit] = (),
        dt: float = 1e-3,
        *,
        osqp_settings: dict[str, object] | None = None,
        fast_path: bool = True,
    ) -> None:
        if not tasks:
            raise InputError(field="tasks", value="[]", expected="at least one task")
        if not (np.isfinite(dt) and 0.0 < dt <= 0.1):
            raise InputError(field="dt", value=dt, expected="a control period in (0, 0.1] s")
        self.model = model
        self.dt = float(dt)
        self.tasks = list(tasks)
        self.limits = list(limits)
        self.box_limits = [lim for lim in self.limits if isinstance(lim, BoxLimit)]
        self.row_limits = [lim for lim in self.limits if not isinstance(lim, BoxLimit)]
        nv = self.nv = model.nv
        # --- stacked task arrays (views per task, made once) ------------------------------
        self.k = sum(t.dim for t in self.tasks)
        self._J = np.zeros((self.k, nv))
        self._r = np.zeros(self.k)
        self._task_views: list[tuple[Task, Array, Array]] = []
        row = 0
        for t in self.tasks:
            Jv, rv = self._J[row : row + t.dim], self._r[row : row + t.dim]
            if t.constant_jacobian:
                t.fill(model, Jv, rv)
            self._task_views.append((t, Jv, rv))
            row += t.dim
        w = np.concatenate([t.weight for t in self.tasks])
        self.cost_scale = 1.0 / float(np.max(w))  # normalise the objective for OSQP
        self._sw = np.sqrt(w * self.cost_scale)[:, None]
        self._sw1 = self._sw[:, 0].copy()
        self._Jw = np.zeros((self.k, nv))
        self._rw = np.zeros(self.k)
        self._H = np.zeros((nv, nv))
        self._g = np.zeros(nv)
        # --- constraint arrays -----------------------------------------------------------
        self.m_rows = sum(lim.rows for lim in self.row_limits)
        self._G = np.zeros((self.m_rows, nv))
        self._h = np.zeros(self.m_rows)
        self._Gdq = np.zeros(self.m_rows)
        self._limit_views: list[tuple[Limit, Array, Array]] = []
        row = 0
        for lim in self.row_limits:
            self._limit_views.append(
                (lim, self._G[row : row + lim.rows], self._h[row : row + lim.rows])
            )
            row += lim.rows
        m = nv + self.m_rows
        self._l = np.full(m, -_INF)
        self._u = np.full(m, _INF)
        self._lo = self._l[:nv]
        self._hi = self._u[:nv]
        self._u_rows = self._u[nv:]
        # boxes as upper bounds of [dq; −dq]: constant ones intersected once
        self._U0 = np.full((2, nv), _INF)
        for lim in self.box_limits:
            if lim.constant:
                np.minimum(self._U0, lim.upper(model, self.dt), out=self._U0)
        self._box_varying = [lim for lim in self.box_limits if not lim.constant]
        self._U = np.zeros((2, nv))
        self._U_hi, self._U_lo = self._U[0], self._U[1]
        self.dq_prev = np.zeros(nv)
        for lim in self.box_limits:
            if hasattr(lim, "set_previous"):  # acceleration limits read the previous command
                lim.dq_prev = self.dq_prev
        self._varying_tasks = [
            (t, Jv, rv) for t, Jv, rv in self._task_views if not t.constant_jacobian
        ]
        self._rate_tasks = [
            (t, rv) for t, _, rv in self._task_views if t.constant_jacobian and not t.constant_rate
        ]
        # --- fixed sparsity pattern ------------------------------------------------------
        # P: dense upper triangle, column-major.  Px[k] = H[rows[k], cols[k]].
        cols, rows = [], []
        for j in range(nv):
            for i in range(j + 1):
                rows.append(i)
                cols.append(j)
        self._P_flat = np.asarray(rows) * nv + np.asarray(cols)
        self._Px = np.zeros(len(rows))
        P_indptr = np.concatenate([[0], np.cumsum(np.arange(1, nv + 1))])
        # A = [I; G]: column j holds row j (1) then rows nv..nv+m_rows-1 (G[:, j]).
        A_indices = np.concatenate(
            [np.concatenate([[j], nv + np.arange(self.m_rows)]) for j in range(nv)]
        )
        A_indptr = np.arange(nv + 1) * (1 + self.m_rows)
        self._Ax = np.zeros(nv * (1 + self.m_rows))
        self._Ax_mat = self._Ax.reshape(nv, 1 + self.m_rows)  # row j = column j of A
        self._Ax_mat[:, 0] = 1.0
        P0 = sp.csc_matrix((np.ones(len(rows)), np.asarray(rows), P_indptr), shape=(nv, nv))
        A0 = sp.csc_matrix((self._Ax.copy(), A_indices, A_indptr), shape=(m, nv))
        A0.data[:] = 1.0  # structural nonzeros everywhere (no implicit zeros in the pattern)
        settings = dict(DEFAULT_OSQP_SETTINGS)
        settings.update(osqp_settings or {})
        self.settings = settings
        self.solver = osqp.OSQP()
        self.solver.setup(P0, np.zeros(nv), A0, np.full(m, -1.0), np.full(m, 1.0), **settings)
        self._ext = getattr(self.solver, "_solver", None) if fast_path else None
        self.fast_path = self._ext is not None
        self._zero = np.zeros(nv)
        self._x = np.zeros(nv)
        self.last: ControlResult | None = None
        self.faults = 0
        self.ticks = 0

    # --- public API --------------------------------------------------------------------

    def step(self, q: Array, dq_prev: Array | None = None) -> ControlResult:
        """Update the model at ``q`` [rad] and solve; ``dq_prev`` [rad/s] is the velocity of
        the last period (default: the previous command).  Never raises."""
        t0 = time.perf_counter()
        try:
            self.model.update(q)
        except Exception as exc:  # a bad q must not escape the loop
            return self._fault("exception", f"model update failed: {exc}", t0, 0.0)
        return self._solve(dq_prev, t0)

    def solve(self, dq_prev: Array | None = None) -> ControlResult:
        """Solve at the model's current state (the caller already ran ``model.update``)."""
        return self._solve(dq_prev, time.perf_counter())

    def cost(self, dq: Array) -> float:
        """Total task cost ``Σ ‖J dq + r‖²_W`` at the current model state (unscaled)."""
        return float(sum(t.cost(self.model, dq) for t in self.tasks))

    # --- internals ---------------------------------------------------------------------

    def _solve(self, dq_prev: Array | None, t0: float) -> ControlResult:
        try:
            return self._solve_unsafe(dq_prev, t0)
        except Exception as exc:
            log.exception("controller tick failed")
            return self._fault("exception", f"{type(exc).__name__}: {exc}", t0, 0.0)

    def _solve_unsafe(self, dq_prev: Array | None, t0: float) -> ControlResult:
        model, dt = self.model, self.dt
        if dq_prev is not None:
            self.dq_prev[:] = dq_prev  # shared with the acceleration limits
        # cost
        for task, Jv, rv in self._varying_tasks:
            task.fill(model, Jv, rv)
        for task, rv in self._rate_tasks:
            task.fill_rate(model, rv)
        np.multiply(self._J, self._sw, out=self._Jw)
        np.multiply(self._r, self._sw1, out=self._rw)
        Jw_T = self._Jw.T
        np.dot(Jw_T, self._Jw, out=self._H)
        np.dot(Jw_T, self._rw, out=self._g)
        self._H.take(self._P_flat, out=self._Px)
        # constraints: boxes, then the dense rows
        U = self._U
        src = self._U0
        for lim in self._box_varying:
            np.minimum(src, lim.upper(model, dt), out=U)
            src = U
        if src is not U:
            np.copyto(U, src)
        lo, hi = self._lo, self._hi
        np.negative(self._U_lo, out=lo)
        hi[:] = self._U_hi
        if self.m_rows:
            for lim, Gv, hv in self._limit_views:
                lim.fill(model, dt, Gv, hv)
            self._Ax_mat[:, 1:] = self._G.T
            self._u_rows[:] = self._h
        if (lo > hi).any():
            j = int(np.argmax(lo - hi))
            return self._fault(
                "infeasible bounds",
                f"joint '{model.joint_names[j]}': velocity bounds lo {lo[j]:.4g} > "
                f"hi {hi[j]:.4g} rad/s (position/velocity/acceleration limits conflict)",
                t0,
                0.0,
            )
        # solve
        t1 = time.perf_counter()
        if self._ext is not None:
            ext = self._ext
            ext.update_data_vec(q=self._g, l=self._l, u=self._u)
            ext.update_data_mat(P_x=self._Px, P_i=None, A_x=self._Ax, A_i=None)
            ext.solve()
            info = ext.info
            code, iters = int(info.status_val), int(info.iter)
            x = ext.solution.x
        else:
            self.solver.update(Px=self._Px, q=self._g, Ax=self._Ax, l=self._l, u=self._u)
            res = self.solver.solve(raise_error=False)
            code, iters, x = int(res.info.status_val), int(res.info.iter), res.x
        t2 = time.perf_counter()
        if code not in _SOLVED_CODES or x is None:
            return self._fault("solver", f"OSQP: {_status_text(code)}", t0, t2 - t1, iters)
        dq = self._x
        np.maximum(x, lo, out=dq)  # OSQP meets the bounds to its tolerance only
        np.minimum(dq, hi, out=dq)
        if not math.isfinite(float(dq @ dq)):
            return self._fault("solver", "OSQP: non-finite solution", t0, t2 - t1, iters)
        viol = 0.0
        if self.m_rows:
            np.dot(self._G, dq, out=self._Gdq)
            self._Gdq -= self._h
            viol = max(0.0, float(self._Gdq.max()))
            if viol > 1e-3:
                return self._fault(
                    "solver", f"OSQP: solution violates a limit row by {viol:.3g}", t0, t2 - t1
                )
        out = dq.copy()
        self.dq_prev[:] = out
        self.ticks += 1
        res = ControlResult(
            out, True, _status_text(code), None, iters, t2 - t1, time.perf_counter() - t0, viol
        )
        self.last = res
        return res

    def _fault(
        self, kind: str, message: str, t0: float, solve_time: float, iters: int = 0
    ) -> ControlResult:
        self.faults += 1
        self.ticks += 1
        self.dq_prev[:] = 0.0
        log.warning("controller fault (%s): %s -> hold", kind, message)
        res = ControlResult(
            self._zero.copy(),
            False,
            kind,
            message,
            iters,
            solve_time,
            time.perf_counter() - t0,
            float("nan"),
        )
        self.last = res
        return res

    def __repr__(self) -> str:
        return (
            f"QPController(nv={self.nv}, tasks={[t.name for t in self.tasks]}, "
            f"limits={[lim.name for lim in self.limits]}, dt={self.dt:g})"
        )


class DrillQP(NamedTuple):
    """The default drill-axis controller and the handles the loop needs each tick."""

    controller: QPController
    target: PathTarget
    depth_stop: DepthStopLimit
    posture: PostureTask


def make_drill_qp(
    model: RobotModel,
    planned_depth: float,
    q_ref: Array | None = None,
    *,
    T_base_path: Array | None = None,
    depth_margin: float = 2e-4,
    dt: float = 1e-3,
    velocity_scale: float = 1.0,
    gains: float = 20.0,
    fast_path: bool = True,
) -> DrillQP:
    """The design card's QP: lateral, axis-alignment and depth tasks on one
    :class:`PathTarget`, posture toward ``q_ref`` (default: the model's current q), damping;
    joint position / velocity / acceleration limits and the depth stop at
    ``planned_depth − depth_margin`` [m]."""
    target = PathTarget(T_base_path)
    q_ref = np.array(model.q if q_ref is None else q_ref, dtype=float)
    posture = PostureTask(q_ref)
    tasks = [
        LateralTask(target, gain=gains),
        AxisAlignmentTask(target, gain=gains),
        DepthTask(target, gain=gains),
        posture,
        DampingTask(model.nv),
    ]
    accel = JointAccelerationLimit(model)
    stop = DepthStopLimit(target, planned_depth, margin=depth_margin, acceleration=accel)
    limits = [
        JointPositionLimit(model),
        JointVelocityLimit(model, scale=velocity_scale),
        accel,
        stop,
    ]
    ctrl = QPController(model, tasks, limits, dt, fast_path=fast_path)
    return DrillQP(ctrl, target, stop, posture)
