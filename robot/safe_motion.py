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
  sideways while it is below the bone surface.  In a bone that moves sideways (a jerk of the
  jaw) "not sideways" means relative to the bone: the loop anchors the axis at the tip less
  the lateral admittance's offset and adds the offset back every tick
  (:mod:`robot.lateral_admittance`), so the retract follows the bone's lateral motion as the
  hole wall's force shows it.
- :class:`RetractAxis` — that axis through a retract: fixed to the patient (moving with the
  tracked path frame) while tracking is fresh, frozen in ``base`` for the rest of the retract
  once it was not (an estimate that comes back after a gap may jump: it must not pull the bur
  sideways), and frozen from the onset when the tracked axis itself is in doubt (an axis
  mismatch at resume); the onset's estimated depth, so the retract is judged along its own
  axis (onset depth + travel along it).
- :class:`PatientHold` — a hold at zero velocity relative to the patient: the tip's pose at
  the hold's onset, fixed in the (tracked) path frame and moving with it, as the QP's target.
  Anchored afresh whenever it is (re)started, so a patient who moved while the arm was held in
  base never pulls the tip back sideways.

Units: rad/s, rad/s², s, m.
"""

from __future__ import annotations

import numpy as np

from planning.se3 import Array, frame_from_z, invert
from robot.target import PathTarget

_V0 = (0.0, 0.0, 0.0)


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


class RetractAxis:
    """The axis a retract leaves along, through the retract (module docstring)."""

    def __init__(self) -> None:
        self.target = PathTarget()  # the drill's axis at the onset, in base
        self.depth0: float | None = None  # the estimated depth at the onset [m]
        self.frozen = False  # frozen in base
        self._T_path_retract = np.eye(4)  # the axis in the path frame

    def reset(self) -> None:
        self.depth0, self.frozen = None, False

    def start(self, T_base_anchor: Array, axis: PathTarget, depth: float, frozen: bool) -> None:
        """The onset: the drill's axis through the anchor (4×4, its z the drill's), the
        tracked ``axis`` it is fixed to, the estimated ``depth`` [m]; ``frozen``: in base
        from the start."""
        T_onset = retract_axis(T_base_anchor[:3, 3], T_base_anchor[:3, 2])
        self._T_path_retract = invert(axis.T_base_path) @ T_onset  # fixed to the patient
        self.depth0, self.frozen = float(depth), bool(frozen)
        self.target.set(T_onset, validate=False)

    def update(self, axis: PathTarget, fresh: bool) -> PathTarget:
        """This tick's retract axis (pose and velocity) on the tracked ``axis``."""
        rt = self.target
        self.frozen = self.frozen or not fresh
        if not self.frozen:
            rt.set(axis.T_base_path @ self._T_path_retract, validate=False)
            rt.set(velocity=axis.point_velocity(rt.origin), angular_velocity=axis.w_f)
        else:
            rt.set(velocity=_V0, angular_velocity=_V0)
        return rt

    def deviations(self, p_tip: Array, z_tip: Array) -> tuple[float, float, float]:
        """Lateral [m], angle [rad] and depth [m] of the tip against the retract's axis,
        the depth as the onset's plus the travel along it."""
        lateral, angle, d = self.target.deviations(p_tip, z_tip)
        return lateral, angle, (0.0 if self.depth0 is None else self.depth0) + d


class PatientHold:
    """The target of a hold relative to the patient (module docstring)."""

    def __init__(self) -> None:
        self.target = PathTarget()
        self.active = False
        self._T_path_hold = np.eye(4)

    def release(self) -> None:
        """Stop following (the next :meth:`follow` anchors afresh)."""
        self.active = False

    def follow(self, axis: PathTarget, T_base_tip: Array) -> PathTarget:
        """The hold's target now on the moving ``axis`` (its pose and velocity); anchored at
        ``T_base_tip`` (4×4) when not active."""
        if not self.active:
            self._T_path_hold = invert(axis.T_base_path) @ T_base_tip
            self.active = True
        ht = self.target
        ht.set(axis.T_base_path @ self._T_path_hold, validate=False)
        ht.set(velocity=axis.point_velocity(ht.origin), angular_velocity=axis.w_f)
        return ht


__all__ = ["PatientHold", "RetractAxis", "retract_axis", "stop_velocity"]
