"""Build once: the drill QP's fixed structure, as typed pieces (mink's ``build_ik``).

:func:`build_qp` turns tasks and limits into the arrays the controller fills every tick and the
OSQP problem's fixed sparsity pattern; nothing here runs per tick.  The pieces:

- :class:`Objective` ``(H, c)``: ``½ dqᵀ H dq + cᵀ dq`` with ``H = Jᵀ W J``, ``c = Jᵀ W r``
  (mink's ``Objective``), and the :class:`TaskStack` it is computed from — every task's rows
  of one stacked ``J`` and ``r`` (views made once), the weights and which tasks must be
  refilled per tick;
- :class:`Constraint` ``(G, h)``: the general limits' rows ``G dq ≤ h`` (mink's
  ``Constraint``), in the :class:`RowStack`;
- :class:`BoxStack`: the box limits as upper bounds of ``[dq; −dq]`` — the constant ones
  intersected here, once;
- :class:`Sparsity`: ``P`` (dense upper triangle, CSC order) and ``A = [I; G]`` as data arrays
  of a fixed pattern, ``l``/``u`` with their views, and the setup matrices ``P0``, ``A0``.

Units: rad/s for ``dq``; the task rows in their own units, scaled by ``cost_scale``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from planning.se3 import Array
from robot.limits import BoxLimit, Limit
from robot.model import RobotModel
from robot.tasks import Task

#: OSQP's infinity.
INF = 1e30


class Objective(NamedTuple):
    """``½ dqᵀ H dq + cᵀ dq`` (filled in place every tick).

    H: Hessian (nv, nv).
    c: linear term (nv,).
    """

    H: Array
    c: Array


class Constraint(NamedTuple):
    """``G dq ≤ h`` (filled in place every tick).

    G: the general limits' rows (m, nv).
    h: their bounds (m,).
    """

    G: Array
    h: Array


class TaskStack(NamedTuple):
    """The tasks' stacked rows.

    J: stacked Jacobians (k, nv).
    r: stacked rates ``gain·e − ṙ`` (k,).
    sqrt_w: √(weight · cost_scale) as a column (k, 1); sqrt_w1: the same as a vector (k,).
    Jw, rw: work arrays for the weighted rows.
    views: each task with its rows of ``J`` and ``r``.
    varying: the tasks whose Jacobian depends on ``q`` (refilled every tick).
    rate_only: tasks with a constant Jacobian whose rate changes (only the rate refilled).
    cost_scale: 1 / the largest weight (normalises the objective for OSQP).
    """

    J: Array
    r: Array
    sqrt_w: Array
    sqrt_w1: Array
    Jw: Array
    rw: Array
    views: list[tuple[Task, Array, Array]]
    varying: list[tuple[Task, Array, Array]]
    rate_only: list[tuple[Task, Array]]
    cost_scale: float


class RowStack(NamedTuple):
    """The general limits' rows.

    constraint: ``(G, h)``; Gdq: work array (m,).
    views: each limit with its rows of ``G`` and ``h``.
    """

    constraint: Constraint
    Gdq: Array
    views: list[tuple[Limit, Array, Array]]


class BoxStack(NamedTuple):
    """The box limits as upper bounds ``U`` of ``[dq; −dq]`` (2, nv).

    U0: the intersection of the constant boxes (made once).
    U: work array; U_hi, U_lo: its rows.
    varying: the boxes intersected every tick.
    """

    U0: Array
    U: Array
    U_hi: Array
    U_lo: Array
    varying: list[BoxLimit]


class Sparsity(NamedTuple):
    """OSQP's data arrays of the fixed pattern.

    P_flat: flat indices into ``H`` of ``P``'s upper triangle (column-major); Px: its data.
    Ax: ``A = [I; G]`` data, column by column; Ax_mat: the same as (nv, 1 + m), row j =
    column j of ``A`` (``[:, 0]`` the identity, ``[:, 1:]`` = ``Gᵀ``).
    l, u: the bounds (nv + m,); lo, hi: the box part (views); u_rows: the rows' part (view).
    P0, A0: the matrices of the one-time setup (structural nonzeros everywhere).
    """

    P_flat: Array
    Px: Array
    Ax: Array
    Ax_mat: Array
    l: Array
    u: Array
    lo: Array
    hi: Array
    u_rows: Array
    P0: sp.csc_matrix
    A0: sp.csc_matrix


class QPStructure(NamedTuple):
    """Everything :func:`build_qp` makes: the sizes (``nv`` joint velocities, ``m_rows``
    general limit rows), the typed pieces above, and ``last_integration``: the limits told
    the last period's velocity before every solve
    (:meth:`robot.limits.Limit.set_last_integration`)."""

    nv: int
    m_rows: int
    dt: float
    tasks: list[Task]
    limits: list[Limit]
    objective: Objective
    stack: TaskStack
    rows: RowStack
    boxes: BoxStack
    sparsity: Sparsity
    last_integration: list[Limit]


def build_tasks(model: RobotModel, tasks: Sequence[Task]) -> TaskStack:
    """Stack the tasks' rows; constant Jacobians (and constant rates) are filled here."""
    nv = model.nv
    k = sum(t.dim for t in tasks)
    J, r = np.zeros((k, nv)), np.zeros(k)
    views: list[tuple[Task, Array, Array]] = []
    row = 0
    for t in tasks:
        Jv, rv = J[row : row + t.dim], r[row : row + t.dim]
        if t.constant_jacobian:
            t.fill(model, Jv, rv)
        views.append((t, Jv, rv))
        row += t.dim
    w = np.concatenate([t.weight for t in tasks])
    cost_scale = 1.0 / float(np.max(w))
    sqrt_w = np.sqrt(w * cost_scale)[:, None]
    varying = [(t, Jv, rv) for t, Jv, rv in views if not t.constant_jacobian]
    rate_only = [(t, rv) for t, _, rv in views if t.constant_jacobian and not t.constant_rate]
    return TaskStack(
        J, r, sqrt_w, sqrt_w[:, 0].copy(), np.zeros((k, nv)), np.zeros(k), views, varying,
        rate_only, cost_scale,
    )  # fmt: skip


def build_rows(model: RobotModel, limits: Sequence[Limit]) -> RowStack:
    """The general (non-box) limits' rows."""
    m = sum(lim.rows for lim in limits)
    G, h = np.zeros((m, model.nv)), np.zeros(m)
    views: list[tuple[Limit, Array, Array]] = []
    row = 0
    for lim in limits:
        views.append((lim, G[row : row + lim.rows], h[row : row + lim.rows]))
        row += lim.rows
    return RowStack(Constraint(G, h), np.zeros(m), views)


def build_boxes(model: RobotModel, boxes: Sequence[BoxLimit], dt: float) -> BoxStack:
    """Intersect the constant boxes once; list the varying ones."""
    nv = model.nv
    U0 = np.full((2, nv), INF)
    for lim in boxes:
        if lim.constant:
            np.minimum(U0, lim.upper(model, dt), out=U0)
    U = np.zeros((2, nv))
    return BoxStack(U0, U, U[0], U[1], [lim for lim in boxes if not lim.constant])


def build_sparsity(nv: int, m_rows: int) -> Sparsity:
    """The fixed pattern: ``P`` dense upper triangle, ``A = [I; G]`` dense below ``I``."""
    # P: dense upper triangle, column-major.  Px[k] = H[rows[k], cols[k]].
    cols, rows = [], []
    for j in range(nv):
        for i in range(j + 1):
            rows.append(i)
            cols.append(j)
    P_flat = np.asarray(rows) * nv + np.asarray(cols)
    P_indptr = np.concatenate([[0], np.cumsum(np.arange(1, nv + 1))])
    # A = [I; G]: column j holds row j (1) then rows nv..nv+m_rows-1 (G[:, j]).
    A_indices = np.concatenate([np.concatenate([[j], nv + np.arange(m_rows)]) for j in range(nv)])
    A_indptr = np.arange(nv + 1) * (1 + m_rows)
    Ax = np.zeros(nv * (1 + m_rows))
    Ax_mat = Ax.reshape(nv, 1 + m_rows)
    Ax_mat[:, 0] = 1.0
    m = nv + m_rows
    P0 = sp.csc_matrix((np.ones(len(rows)), np.asarray(rows), P_indptr), shape=(nv, nv))
    A0 = sp.csc_matrix((Ax.copy(), A_indices, A_indptr), shape=(m, nv))
    A0.data[:] = 1.0  # structural nonzeros everywhere (no implicit zeros in the pattern)
    l, u = np.full(m, -INF), np.full(m, INF)
    return Sparsity(P_flat, np.zeros(len(rows)), Ax, Ax_mat, l, u, l[:nv], u[:nv], u[nv:], P0, A0)


def build_qp(
    model: RobotModel, tasks: Sequence[Task], limits: Sequence[Limit], dt: float
) -> QPStructure:
    """The QP's structure for ``tasks`` and ``limits`` at period ``dt`` [s] (module
    docstring); ``model`` gives the sizes and the constant rows and bounds."""
    tasks, limits = list(tasks), list(limits)
    boxes = [lim for lim in limits if isinstance(lim, BoxLimit)]
    general = [lim for lim in limits if not isinstance(lim, BoxLimit)]
    nv = model.nv
    stack = build_tasks(model, tasks)
    rows = build_rows(model, general)
    objective = Objective(np.zeros((nv, nv)), np.zeros(nv))
    m_rows = rows.constraint.h.shape[0]
    return QPStructure(
        nv, m_rows, float(dt), tasks, limits, objective, stack, rows,
        build_boxes(model, boxes, dt), build_sparsity(nv, m_rows),
        [lim for lim in limits if lim.uses_last_integration],
    )  # fmt: skip


__all__ = [
    "INF",
    "BoxStack",
    "Constraint",
    "Objective",
    "QPStructure",
    "RowStack",
    "Sparsity",
    "TaskStack",
    "build_qp",
]
