"""Abstract QP limits: linear inequalities on the joint velocity.

A limit returns ``(G, h)`` with ``G dq ≤ h`` for the joint velocity ``dq`` [rad/s] of the
coming control period ``dt`` [s] (pink's ``compute_qp_inequalities``, in velocity form).

Limits that only bound each joint separately are :class:`BoxLimit` s: they also give
``bounds() -> (lo, hi)`` with ``lo ≤ dq ≤ hi``; the controller intersects all boxes into the
identity block of its constraint matrix (one row per joint, whatever the number of box
limits), and stacks the remaining general limits as dense rows of a fixed count
(:attr:`Limit.rows`), so the QP's sparsity pattern never changes from tick to tick.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence

import numpy as np

from planning.se3 import Array
from robot.model import RobotModel


class Limit(abc.ABC):
    """``G dq ≤ h`` (``rows`` inequalities)."""

    #: Name used in fault messages.
    name: str = "limit"
    #: Number of inequality rows (fixed for the life of the limit).
    rows: int = 0
    #: True when the limit reads the last period's velocity: the controller then calls
    #: :meth:`set_last_integration` before every solve (pink's ``AccelerationLimit``).
    uses_last_integration: bool = False

    def set_last_integration(self, dq_prev: Array) -> None:  # noqa: B027 - optional hook
        """The joint velocity [rad/s] over the last period (ignored unless
        :attr:`uses_last_integration`)."""

    @abc.abstractmethod
    def inequalities(self, model: RobotModel, dt: float) -> tuple[Array, Array]:
        """``(G, h)``: ``G`` of shape (rows, nv), ``h`` of shape (rows,)."""

    def fill(self, model: RobotModel, dt: float, G_out: Array, h_out: Array) -> None:
        """Write ``G`` and ``h`` into preallocated views (the controller's hot path)."""
        G, h = self.inequalities(model, dt)
        G_out[:] = G
        h_out[:] = h

    def __repr__(self) -> str:
        return f"{type(self).__name__}(rows={self.rows})"


class BoxLimit(Limit):
    """Per-joint bounds ``lo ≤ dq ≤ hi`` [rad/s].

    Subclasses implement :meth:`upper`, which returns both bounds as the upper bounds of
    ``[dq; −dq]``: a (2, nv) array ``[hi; −lo]`` (so the controller intersects any number of
    boxes with one ``np.minimum`` each).  ``constant = True`` marks bounds that do not depend
    on the state (intersected once at setup).
    """

    constant: bool = False

    def __init__(self, nv: int) -> None:
        self.nv = int(nv)
        self.rows = 2 * self.nv
        self._U = np.zeros((2, self.nv))

    @abc.abstractmethod
    def upper(self, model: RobotModel, dt: float) -> Array:
        """``[hi; −lo]`` (2, nv); may be an internal buffer (copy it to keep it)."""

    def hard_upper(self, model: RobotModel, dt: float) -> Array | None:
        """The part of :meth:`upper` that is physical and must never be exceeded (the
        velocity and the per-tick acceleration), as ``[hi; −lo]`` (2, nv), or ``None`` when the
        whole box is a soft bound (a position or braking bound, which may be violated
        already: a joint outside its limit).  Read only when the boxes conflict
        (:func:`feasible_box`)."""
        return None

    def bounds(self, model: RobotModel, dt: float) -> tuple[Array, Array]:
        """``(lo, hi)``, each of shape (nv,) (copies)."""
        U = self.upper(model, dt)
        return -U[1], U[0].copy()

    def inequalities(self, model: RobotModel, dt: float) -> tuple[Array, Array]:
        U = self.upper(model, dt)
        eye = np.eye(self.nv)
        return np.vstack([eye, -eye]), np.concatenate([U[0], U[1]])


def feasible_box(
    model: RobotModel, boxes: Sequence[BoxLimit], dt: float, lo: Array, hi: Array
) -> int | None:
    """Make the intersected box ``lo ≤ dq ≤ hi`` feasible in place, or name the joint that
    cannot be.

    The box limits' *hard* parts (:meth:`BoxLimit.hard_upper`: the velocity
    limit and the per-tick acceleration ``|dq − dq_prev| ≤ a_max·dt``) are physical; the
    position and braking bounds are soft (a joint may already be outside its limit, or moving
    toward it faster than the discrete braking bound allows).  For every joint with
    ``lo > hi`` the command is pinned (``lo = hi``) to the point of the hard box nearest the
    soft bounds: a joint outside a limit moves back inward as fast as the acceleration limit
    allows (``dq_prev ± a_max·dt``), a joint braking too late brakes at ``a_max``.

    Args:
        model: the model at this tick's state (for the sizes).
        boxes: all box limits of the QP.
        dt: control period [s].
        lo: lower bounds [rad/s], changed in place.
        hi: upper bounds [rad/s], changed in place.

    Returns:
        ``None`` when the box is now feasible; else the index of a joint whose hard box is
        itself empty (its velocity beyond ``v_max + a_max·dt``: an overspeed, a fault).
    """
    H = np.full((2, model.nv), 1e30)
    for lim in boxes:
        h = lim.hard_upper(model, dt)
        if h is not None:
            np.minimum(H, h, out=H)
    h_lo, h_hi = -H[1], H[0]
    bad = np.flatnonzero(lo > hi)
    empty = bad[h_lo[bad] > h_hi[bad]]
    if empty.size:
        return int(empty[0])
    for j in bad:
        if lo[j] > h_hi[j]:  # the soft bounds want more than the hard box allows upward
            x = h_hi[j]
        elif hi[j] < h_lo[j]:  # ... or downward
            x = h_lo[j]
        else:  # two soft bounds conflict inside the hard box: their middle, kept inside it
            x = min(max(0.5 * (lo[j] + hi[j]), h_lo[j]), h_hi[j])
        lo[j] = hi[j] = x
    return None
