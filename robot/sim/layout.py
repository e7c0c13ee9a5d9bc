"""The simulated dental-chair layout, in the robot ``base`` frame (= the simulation world).

- robot base at the origin, z up (the arm on a cart beside the chair);
- jaw phantom ``jaw_distance`` (0.55 m) in front of the base (+x), 0.30 m above it, its
  arch along x and its occlusal direction up (+z): implant axes point roughly down;
- the stereo camera above and beside the work area (+y side, away from the arm, which reaches
  in from −y), ~0.67 m from the implant site, looking at it (DESIGN.md ``cam``: x right,
  y down, z forward);
- ``q_ready``: a configuration with the drill pointing down 10 mm above the jaw origin and the
  handpiece's handle along +y (found once by inverse kinematics; joints ≥ 1.1 rad inside
  their limits, smallest singular value of the tip Jacobian ≈ 0.19).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from planning.errors import GeometryError
from planning.se3 import Array, as_array, make_transform

#: See the module docstring [rad].
Q_READY = np.array([-0.4665, 0.4066, 0.0062, -1.884, 1.2529, 1.2314, 0.7967])


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)) -> Array:
    """Pose of a camera optical frame (x right, y down, z forward) at ``eye`` looking at
    ``target`` with the image's "up" toward ``up`` (all in the parent frame, m)."""
    eye = as_array(eye, (3,), "eye")
    z = as_array(target, (3,), "target") - eye
    n = np.linalg.norm(z)
    if n < 1e-9:
        raise GeometryError(field="target", value=target, expected="a point away from eye")
    z /= n
    up = as_array(up, (3,), "up")
    x = np.cross(z, up)  # right = down × forward = forward × up
    if np.linalg.norm(x) < 1e-9:
        raise GeometryError(field="up", value=up, expected="not parallel to the view direction")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_transform(np.column_stack([x, y, z]), eye)


@dataclass(frozen=True)
class Layout:
    """Nominal poses in ``base``: ``T_base_jaw`` (jaw phantom), ``T_base_cam`` (camera), and a
    ready configuration ``q_ready`` [rad]."""

    T_base_jaw: Array = field(default_factory=lambda: make_transform(None, (0.55, 0.0, 0.30)))
    T_base_cam: Array = field(
        default_factory=lambda: look_at((0.70, 0.35, 0.85), (0.55, -0.03, 0.33))
    )
    q_ready: Array = field(default_factory=lambda: Q_READY.copy())


def default_layout() -> Layout:
    """The layout described in the module docstring."""
    return Layout()
