"""Abstract QP task, shaped like pink's / mink's.

A task has an error ``e(q)`` (dimension ``dim``) and its Jacobian ``J = ∂e/∂q`` (``dim × nv``,
so that ``ė = J·dq − ṙ`` for a reference moving at rate ``ṙ``).  The controller minimises, over
the joint velocity ``dq`` [rad/s],

    Σ_tasks ‖J dq + gain·e − ṙ‖²_W ,     W = diag(weight)

i.e. every task asks for first-order convergence ``ė = −gain·e`` (time constant ``1/gain`` [s]);
the weights trade tasks against each other.  Subclasses implement :meth:`error` and
:meth:`jacobian`; they read the per-tick state of :class:`robot.model.RobotModel` (updated
once per tick) and, for the path tasks, a shared :class:`robot.target.PathTarget`.

``max_rate`` (optional) saturates the norm of the requested rate ``gain·e − ṙ`` (e.g. the tip
speed [m/s] the lateral task may ask for when far from the axis).
"""

from __future__ import annotations

import abc
import math

import numpy as np
from numpy.typing import ArrayLike

from planning.errors import InputError
from planning.se3 import Array
from robot.model import RobotModel


class Task(abc.ABC):
    """A weighted, first-order task ``‖J dq + gain·e − ṙ‖²_W`` (see the module docstring).

    Parameters
    ----------
    dim: dimension of the error.
    gain: convergence rate [1/s] (≥ 0).
    weight: a positive scalar or ``dim`` positive values; units [cost / error-unit²].
    max_rate: optional bound on ‖gain·e − ṙ‖ (error units per second).
    """

    #: Name used in logs and benchmark output.
    name: str = "task"
    #: True when ``J`` does not depend on ``q`` (the controller fills it once, then only calls
    #: :meth:`fill_rate` per tick).
    constant_jacobian: bool = False
    #: True when, in addition, ``gain·e − ṙ`` is constant (damping): filled once, never again.
    constant_rate: bool = False

    def __init__(
        self,
        dim: int,
        gain: float,
        weight: float | ArrayLike,
        max_rate: float | None = None,
    ) -> None:
        self.dim = int(dim)
        self.gain = _nonneg(gain, f"{self.name}.gain")
        self.weight = _weights(weight, self.dim, f"{self.name}.weight")
        self.sqrt_weight = np.sqrt(self.weight)
        self.max_rate = None if max_rate is None else _positive(max_rate, f"{self.name}.max_rate")

    @abc.abstractmethod
    def error(self, model: RobotModel) -> Array:
        """Task error ``e(q)`` (shape ``(dim,)``) at the model's current configuration."""

    @abc.abstractmethod
    def jacobian(self, model: RobotModel) -> Array:
        """Task Jacobian ``∂e/∂q`` (shape ``(dim, nv)``) at the model's configuration."""

    def reference_rate(self, model: RobotModel) -> Array | None:
        """Rate ``ṙ`` at which the task's reference moves (feed-forward), or ``None``."""
        return None

    def rate(self, model: RobotModel) -> Array:
        """Requested task-space rate residual ``gain·e − ṙ`` (saturated by ``max_rate``)."""
        r = self.gain * self.error(model)
        ff = self.reference_rate(model)
        if ff is not None:
            r = r - ff
        if self.max_rate is not None:
            n = float(np.sqrt(r @ r))
            if n > self.max_rate:
                r = r * (self.max_rate / n)
        return r

    def fill(self, model: RobotModel, J_out: Array, r_out: Array) -> None:
        """Write ``J`` into ``J_out`` (dim × nv) and ``gain·e − ṙ`` into ``r_out`` (dim,).
        The controller calls this with views into its stacked, preallocated arrays."""
        J_out[:] = self.jacobian(model)
        r_out[:] = self.rate(model)

    def _put_rate2(self, r_out: Array, ex: float, ey: float, fx: float, fy: float) -> None:
        """``r_out[:2] = gain·e − ṙ`` for a 2-D task from scalars, saturated by ``max_rate``
        as :meth:`rate` does (the tick's fast path: no small-array temporaries)."""
        g = self.gain
        rx, ry = g * ex - fx, g * ey - fy
        if self.max_rate is not None:
            n = math.sqrt(rx * rx + ry * ry)
            if n > self.max_rate:
                f = self.max_rate / n
                rx, ry = rx * f, ry * f
        r_out[0] = rx
        r_out[1] = ry

    def fill_rate(self, model: RobotModel, r_out: Array) -> None:
        """Write only ``gain·e − ṙ`` (for tasks with a constant Jacobian)."""
        r_out[:] = self.rate(model)

    def cost(self, model: RobotModel, dq: Array) -> float:
        """Value of ``‖J dq + gain·e − ṙ‖²_W`` for a candidate ``dq``."""
        v = self.jacobian(model) @ dq + self.rate(model)
        return float(v @ (self.weight * v))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(dim={self.dim}, gain={self.gain:g})"


def _nonneg(value: float, name: str) -> float:
    v = float(value)
    if not np.isfinite(v) or v < 0:
        raise InputError(field=name, value=value, expected="a finite value ≥ 0")
    return v


def _positive(value: float, name: str) -> float:
    v = float(value)
    if not np.isfinite(v) or v <= 0:
        raise InputError(field=name, value=value, expected="a finite value > 0")
    return v


def _weights(value: float | ArrayLike, dim: int, name: str) -> Array:
    arr = np.asarray(value, dtype=float)
    arr = np.full(dim, float(arr)) if arr.ndim == 0 else arr.copy()
    if arr.shape != (dim,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise InputError(field=name, value=value, expected=f"a positive scalar or {dim} values")
    return arr
