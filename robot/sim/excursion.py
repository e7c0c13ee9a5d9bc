"""Sideways travel of the bur in bone, from the truth: the campaigns' ``max_excursion_mm``.

Entry, apex, angle and depth of the finished hole leave out what the bur did on the way — a
retract dragged sideways through bone, a tip pushed off the axis and back.  The excursion is
the TRUE tip's largest distance off the **planned** axis while it is below the bone surface,
less the drill's radius (inside the planned hole's radius the bur cuts nothing it was not
meant to):

    excursion = max(0, max_{depth > 0} √(x² + y²) − DRILL_RADIUS)

with ``(x, y, depth)`` the TRUE tip (PyBullet's link frame) in the TRUE planned path frame
(``depth`` along the planned axis from the entry).  Simplification (named): the bone surface
is the plane through the planned entry across the axis (as in
:mod:`robot.sim.drilling_load`).  :data:`DRILL_RADIUS`: a Ø 2.0 mm pilot twist drill, the
first drill of the osteotomy sequence (its radius is what the bur's side cuts beyond its
tip's path).  Units: m.
"""

from __future__ import annotations

import math

import numpy as np

from planning.errors import InputError
from planning.se3 import Array, invert

#: The drill's radius [m] (a Ø 2.0 mm pilot twist drill).
DRILL_RADIUS = 1.0e-3
#: The excursion beyond which a trial counts as a violation [m] (issue 14).
EXCURSION_LIMIT = 0.5e-3


def excursion(tip_path: Array, radius: float = DRILL_RADIUS) -> float:
    """The excursion [m] (module docstring) of the TRUE tip positions ``tip_path`` (N×3) in the
    planned path frame; 0 when the tip never went below the surface.

    Raises:
        InputError: ``tip_path`` not N×3, or a negative ``radius``.
    """
    p = np.asarray(tip_path, dtype=float).reshape(-1, 3) if np.size(tip_path) else np.zeros((0, 3))
    if not (math.isfinite(radius) and radius >= 0):
        raise InputError(field="radius", value=radius, expected="≥ 0 m")
    below = p[p[:, 2] > 0.0]
    if not len(below):
        return 0.0
    return max(0.0, float(np.max(np.hypot(below[:, 0], below[:, 1]))) - radius)


def excursion_in_ct(tip_ct: Array, T_ct_path: Array, radius: float = DRILL_RADIUS) -> float:
    """:func:`excursion` of a TRUE tip path in ct (N×3) against the plan's ``T_ct_path``."""
    p = np.asarray(tip_ct, dtype=float).reshape(-1, 3)
    T = invert(T_ct_path)
    return excursion(p @ T[:3, :3].T + T[:3, 3], radius)


class ExcursionMeter:
    """:func:`excursion` tick by tick (the TRUE tip in the TRUE path frame)."""

    def __init__(self, radius: float = DRILL_RADIUS) -> None:
        self.radius = float(radius)
        self.max_lateral = 0.0  # the largest distance off the axis below the surface [m]

    def add(self, p_path: Array) -> None:
        """One tick's TRUE tip in the planned path frame [m]."""
        if p_path[2] > 0.0:
            self.max_lateral = max(self.max_lateral, math.hypot(p_path[0], p_path[1]))

    @property
    def value(self) -> float:
        """The excursion so far [m]."""
        return max(0.0, self.max_lateral - self.radius)


__all__ = ["DRILL_RADIUS", "EXCURSION_LIMIT", "ExcursionMeter", "excursion", "excursion_in_ct"]
