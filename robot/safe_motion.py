"""Safe motions of the drilling loop: an acceleration-limited stop and a straight retract.

- :func:`stop_velocity` — the command of one tick of a stop (hold, fault, a loop exception):
  the last command scaled down uniformly, so that no joint changes its velocity by more than
  ``a_max·dt`` in one tick.  Scaling all joints by one factor keeps the joint-space direction,
  so the tip keeps its (to first order, straight) path while it brakes: a stop never swerves.
  From ``dq`` the stop takes ``max_j |dq_j| / a_max,j`` seconds.
- :func:`retract_axis` — the axis a retraction leaves along: the drill's **current** axis
  through the tip, frozen in ``base`` at the onset.  Backing out along it is straight out of the
  hole the bur is in, whatever the estimated planned axis does meanwhile (a deviation that
  caused the retract, a camera bump, a jump of the tracked axis), so the tip never moves
  sideways while it is below the bone surface.

Units: rad/s, rad/s², s, m.
"""

from __future__ import annotations

import numpy as np

from planning.se3 import Array, frame_from_z


def stop_velocity(dq: Array, a_max: Array, dt: float) -> Array:
    """One tick of an acceleration-limited stop from the velocity ``dq`` [rad/s].

    .. math::

        dq' = s\\,dq, \\qquad s = \\max\\Bigl(0,\\; 1 - \\min_j \\frac{a_{max,j}\\,dt}{|dq_j|}\\Bigr)

    Args:
        dq: the last period's joint velocity command [rad/s].
        a_max: joint acceleration limits [rad/s²] (> 0).
        dt: control period [s].

    Returns:
        The next command [rad/s]: ``dq`` scaled toward zero (exact zero once within one
        tick's acceleration of rest).
    """
    mag = np.abs(dq)
    moving = mag > 0.0
    if not moving.any():
        return np.zeros_like(dq)
    scale = 1.0 - float(np.min(a_max[moving] * dt / mag[moving]))
    if scale <= 1e-9:  # within one tick's acceleration of rest (rounding included)
        return np.zeros_like(dq)
    return dq * scale


def retract_axis(p_base_tip: Array, z_base_tip: Array) -> Array:
    """The retraction's axis: a path frame at the tip [m] with z along the drill's current
    axis (the tip frame's z in ``base``), as a 4×4 ``T_base_retract``."""
    z = np.asarray(z_base_tip, dtype=float)
    return frame_from_z(z / np.linalg.norm(z), np.asarray(p_base_tip, dtype=float))


__all__ = ["retract_axis", "stop_velocity"]
