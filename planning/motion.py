"""Kinematic state and per-DOF limits shared by the motion profiles.

:class:`State` (position, velocity, acceleration, phase label) and :class:`Limits`
(velocity, acceleration and jerk limits, optional position bounds) are used by the
offline profiles (:mod:`planning.trajectory`) and the online interface
(:mod:`planning.online_trajectory`).  Units: metres (or radians for joints), seconds.
Bad limits raise :class:`TrajectoryError` naming the field.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import ruckig
from numpy.typing import ArrayLike

from planning.errors import DentnavError, TrajectoryError
from planning.se3 import Array, as_array

MM = 1e-3


class State(NamedTuple):
    """Kinematic state at one time: position, velocity, acceleration (n-vectors) and
    the label of the phase it belongs to."""

    position: Array
    velocity: Array
    acceleration: Array
    phase: str = ""


def _vec(value: ArrayLike, n: int | None, name: str) -> Array:
    try:
        return as_array(np.atleast_1d(np.asarray(value, dtype=np.float64)), (n,), name)
    except (DentnavError, TypeError, ValueError) as exc:
        raise TrajectoryError(
            f"{exc}", field=name, value=value, expected=f"{n or 'N'} finite numbers"
        ) from None


@dataclass(frozen=True)
class Limits:
    """Per-DOF kinematic limits (> 0), optional position bounds."""

    max_velocity: Array
    max_acceleration: Array
    max_jerk: Array
    min_position: Array | None = None
    max_position: Array | None = None

    def __post_init__(self) -> None:
        v = _vec(self.max_velocity, None, "max_velocity")
        n = len(v)
        for name in ("max_velocity", "max_acceleration", "max_jerk"):
            arr = _vec(getattr(self, name), n, name)
            bad = np.flatnonzero(~(arr > 0))
            if bad.size:
                raise TrajectoryError(
                    field=f"{name}[{bad[0]}]",
                    value=float(arr[bad[0]]),
                    expected="a finite limit > 0",
                )
            object.__setattr__(self, name, arr)
        for name in ("min_position", "max_position"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _vec(getattr(self, name), n, name))
        if self.min_position is not None and self.max_position is not None:
            bad = np.flatnonzero(self.min_position >= self.max_position)
            if bad.size:
                raise TrajectoryError(
                    field=f"min_position[{bad[0]}]",
                    value=float(self.min_position[bad[0]]),
                    expected=f"< max_position ({self.max_position[bad[0]]:g})",
                )

    @property
    def dofs(self) -> int:
        return len(self.max_velocity)

    @staticmethod
    def uniform(dofs: int, velocity: float, acceleration: float, jerk: float) -> Limits:
        return Limits(np.full(dofs, velocity), np.full(dofs, acceleration), np.full(dofs, jerk))

    def check_position(self, p: Array, name: str) -> None:
        for bound, sign, word in (
            (self.min_position, -1, "≥ min_position"),
            (self.max_position, 1, "≤ max_position"),
        ):
            if bound is not None:
                bad = np.flatnonzero(sign * (p - bound) > 1e-12)
                if bad.size:
                    i = bad[0]
                    raise TrajectoryError(
                        field=f"{name}[{i}]", value=float(p[i]), expected=f"{word} ({bound[i]:g})"
                    )

    def _fill(self, inp: ruckig.InputParameter) -> None:
        inp.max_velocity = self.max_velocity.tolist()
        inp.max_acceleration = self.max_acceleration.tolist()
        inp.max_jerk = self.max_jerk.tolist()
