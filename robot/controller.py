"""QP task controller on one persistent OSQP solver (the design card's "QP task solver").

Built once (:mod:`robot.qp_build`: the typed pieces and the fixed sparsity pattern), then
solved every control tick, at the joint configuration ``q`` [rad]:

1. :meth:`RobotModel.update` — one Pinocchio pass (FK + joint Jacobians + frame placements),
   by the model's owner (the loop), which then hands the model to :meth:`QPController.solve`;
2. each task writes its Jacobian and requested rate into rows of one preallocated stack, so
   the cost ``Σ ‖J dq + gain·e − ṙ‖²_W`` becomes ``½ dqᵀ P dq + gᵀ dq`` with
   ``P = Jᵀ W J``, ``g = Jᵀ W r`` (dense ``nv × nv``, upper triangle in CSC order);
3. box limits (joint position, velocity, acceleration) are intersected into
   ``lo ≤ dq ≤ hi`` (made feasible when they conflict: :func:`robot.limits.feasible_box`)
   — the identity block of ``A`` — and general limits (the depth stop)
   fill dense rows below it: ``A = [I; G]``, ``l = [lo; −∞]``, ``u = [hi; h]``;
4. the one ``osqp.OSQP`` object set up in ``__init__`` is updated **in place**
   (``update(Px=…, q=…, Ax=…, l=…, u=…)`` with the data arrays of the fixed sparsity
   pattern) and re-solved from the previous solution (warm start).

The result's ``dq`` [rad/s] is the velocity command for the next period ``dt``.  A failed
solve (an overspeed, OSQP not ``solved`` — ``solved inaccurate`` included —, a non-finite
output, any exception) never raises:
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
    SingularityGuard,
    feasible_box,
)
from robot.model import RobotModel
from robot.qp_build import QPStructure, Sparsity, build_qp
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

_STATUS = {
    int(v): k.removeprefix("OSQP_").lower().replace("_", " ")
    for k, v in SolverStatus.__members__.items()
}
#: Only a converged solve is accepted: ``solved inaccurate`` (OSQP stopped at ``max_iter``
#: or on a loose criterion) is a solver failure and holds.
_SOLVED_CODES = (int(SolverStatus.OSQP_SOLVED),)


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

    Built once (:func:`robot.qp_build.build_qp` and the OSQP setup), then :meth:`solve`
    each tick at the state of the model it is given.

    Args:
        model: the arm model (sizes, constant rows and bounds; the controller keeps no
            reference to it: each :meth:`solve` receives the model explicitly).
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
        self.qp: QPStructure = build_qp(model, tasks, limits, dt)
        self.settings: dict[str, object] = {**DEFAULT_OSQP_SETTINGS, **(osqp_settings or {})}
        self.solver = _setup_osqp(self.qp.sparsity, self.settings)
        self._ext = getattr(self.solver, "_solver", None) if fast_path else None
        self.fast_path = self._ext is not None
        self.dq_prev = np.zeros(self.qp.nv)  # the last period's velocity [rad/s]
        self._x = np.zeros(self.qp.nv)
        self._boxes = [lim for lim in self.qp.limits if isinstance(lim, BoxLimit)]
        self.last: ControlResult | None = None
        self.bound_conflicts = 0  # ticks whose soft bounds were reconciled (feasible_box)
        self.faults = 0
        self.ticks = 0

    @property
    def nv(self) -> int:
        """Number of joint velocities."""
        return self.qp.nv

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return self.qp.dt

    @property
    def tasks(self) -> list[Task]:
        return self.qp.tasks

    @property
    def limits(self) -> list[Limit]:
        return self.qp.limits

    @property
    def cost_scale(self) -> float:
        """Factor applied to the task weights (1 / the largest)."""
        return self.qp.stack.cost_scale

    # --- public API --------------------------------------------------------------------

    def solve(self, model: RobotModel, dq_prev: Array | None = None) -> ControlResult:
        """Solve at ``model``'s current state (its owner already ran ``model.update``);
        ``dq_prev`` [rad/s] is the velocity of the last period (default: the previous
        command).  Never raises."""
        t0 = time.perf_counter()
        try:
            return self._solve(model, dq_prev, t0)
        except Exception as exc:
            log.exception("controller tick failed")
            return self._fault("exception", f"{type(exc).__name__}: {exc}", t0, 0.0)

    def cost(self, model: RobotModel, dq: Array) -> float:
        """Total task cost ``Σ ‖J dq + r‖²_W`` at ``model``'s state (unscaled)."""
        return float(sum(t.cost(model, dq) for t in self.qp.tasks))

    # --- one tick ------------------------------------------------------------------------

    def _solve(self, model: RobotModel, dq_prev: Array | None, t0: float) -> ControlResult:
        qp = self.qp
        if dq_prev is not None:
            self.dq_prev[:] = dq_prev
        for lim in qp.last_integration:
            lim.set_last_integration(self.dq_prev)
        _fill_objective(qp, model)
        lo, hi = _fill_constraints(qp, model)
        if (lo > hi).any():
            j = feasible_box(model, self._boxes, qp.dt, lo, hi)
            if j is not None:
                return self._fault(
                    "infeasible bounds",
                    f"joint '{model.joint_names[j]}': velocity {self.dq_prev[j]:.4g} rad/s "
                    "outside what the velocity and acceleration limits allow (overspeed)",
                    t0,
                    0.0,
                )
            self.bound_conflicts += 1
        t1 = time.perf_counter()
        code, iters, x = self._osqp()
        t2 = time.perf_counter()
        if code not in _SOLVED_CODES or x is None:
            return self._fault("solver", f"OSQP: {_status_text(code)}", t0, t2 - t1, iters)
        dq = self._x
        np.maximum(x, lo, out=dq)  # OSQP meets the bounds to its tolerance only
        np.minimum(dq, hi, out=dq)
        if not math.isfinite(float(dq @ dq)):
            return self._fault("solver", "OSQP: non-finite solution", t0, t2 - t1, iters)
        viol = 0.0
        if qp.m_rows:
            G, h = qp.rows.constraint
            Gdq = qp.rows.Gdq
            np.dot(G, dq, out=Gdq)
            Gdq -= h
            viol = max(0.0, float(Gdq.max()))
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

    def _osqp(self) -> tuple[int, int, Array | None]:
        """Update the persistent OSQP problem in place and solve: (status, iterations, x)."""
        S, c = self.qp.sparsity, self.qp.objective.c
        ext = self._ext
        if ext is not None:
            ext.update_data_vec(q=c, l=S.l, u=S.u)
            ext.update_data_mat(P_x=S.Px, P_i=None, A_x=S.Ax, A_i=None)
            ext.solve()
            info = ext.info
            return int(info.status_val), int(info.iter), ext.solution.x
        self.solver.update(Px=S.Px, q=c, Ax=S.Ax, l=S.l, u=S.u)
        res = self.solver.solve(raise_error=False)
        return int(res.info.status_val), int(res.info.iter), res.x

    def _fault(
        self, kind: str, message: str, t0: float, solve_time: float, iters: int = 0
    ) -> ControlResult:
        self.faults += 1
        self.ticks += 1
        self.dq_prev[:] = 0.0
        log.warning("controller fault (%s): %s -> hold", kind, message)
        res = ControlResult(
            np.zeros(self.qp.nv),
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


def _setup_osqp(S: Sparsity, settings: dict[str, object]) -> osqp.OSQP:
    """The one OSQP problem of the controller, on the fixed pattern (updated, never rebuilt)."""
    nv, m = S.P0.shape[0], S.l.shape[0]
    solver = osqp.OSQP()
    solver.setup(S.P0, np.zeros(nv), S.A0, np.full(m, -1.0), np.full(m, 1.0), **settings)
    return solver


def _fill_objective(qp: QPStructure, model: RobotModel) -> None:
    """Tasks → ``H = Jᵀ W J``, ``c = Jᵀ W r`` and ``P``'s data, in place."""
    st, (H, c) = qp.stack, qp.objective
    for task, Jv, rv in st.varying:
        task.fill(model, Jv, rv)
    for task, rv in st.rate_only:
        task.fill_rate(model, rv)
    np.multiply(st.J, st.sqrt_w, out=st.Jw)
    np.multiply(st.r, st.sqrt_w1, out=st.rw)
    Jw_T = st.Jw.T
    np.dot(Jw_T, st.Jw, out=H)
    np.dot(Jw_T, st.rw, out=c)
    H.take(qp.sparsity.P_flat, out=qp.sparsity.Px)


def _fill_constraints(qp: QPStructure, model: RobotModel) -> tuple[Array, Array]:
    """Limits → the box bounds ``lo``, ``hi`` (returned) and the rows of ``A`` and ``u``."""
    bx, S, dt = qp.boxes, qp.sparsity, qp.dt
    U, src = bx.U, bx.U0
    for lim in bx.varying:
        np.minimum(src, lim.upper(model, dt), out=U)
        src = U
    if src is not U:
        np.copyto(U, src)
    lo, hi = S.lo, S.hi
    np.negative(bx.U_lo, out=lo)
    hi[:] = bx.U_hi
    if qp.m_rows:
        for lim, Gv, hv in qp.rows.views:
            lim.fill(model, dt, Gv, hv)
        G, h = qp.rows.constraint
        S.Ax_mat[:, 1:] = G.T
        S.u_rows[:] = h
    return lo, hi


class DrillQP(NamedTuple):
    """The default drill-axis controller and the handles the loop needs each tick."""

    controller: QPController
    target: PathTarget
    depth_stop: DepthStopLimit
    posture: PostureTask
    guard: SingularityGuard | None = None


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
    singularity_guard: bool = True,
) -> DrillQP:
    """The design card's QP: lateral, axis-alignment and depth tasks on one
    :class:`PathTarget`, posture toward ``q_ref`` (default: the model's current q), damping;
    joint position / velocity / acceleration limits, the depth stop at
    ``planned_depth − depth_margin`` [m] and (``singularity_guard``) the
    :class:`~robot.limits.SingularityGuard` that slows and holds the arm near a singularity
    while it moves (inactive, the QP unchanged, away from one)."""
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
    guard = SingularityGuard(model, scale=velocity_scale) if singularity_guard else None
    if guard is not None:
        limits.append(guard)
    ctrl = QPController(model, tasks, limits, dt, fast_path=fast_path)
    return DrillQP(ctrl, target, stop, posture, guard)
