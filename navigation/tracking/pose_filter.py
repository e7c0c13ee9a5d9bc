"""Filters for tracked poses: an α-β (constant-velocity) filter on a rigid pose, and a running
mean of a static pose.

**Why** (robot mode, tracker in the loop): at 0.1 px centroid noise a 5-LED planar marker at
0.65 m from a 120 mm-baseline camera has ≈ 0.3–0.5 mm depth and ≈ 1–2° rotation noise per
frame (the in-plane-axis rotations are seen through the stereo depth only).  The arm's own
kinematics are exact by comparison, so the camera is needed only for what the robot cannot
know — where the jaw is (the patient marker), and where the camera is (from the tool marker)
— and both change slowly: the jaw drifts and breathes by tenths of a millimetre and hardly
rotates; the camera does not move.  So:

* :class:`PoseFilter` — the patient marker: a constant-velocity α-β filter (Kalata 1984;
  Benedict–Bordner gains ``β = α²/(2 − α)``) with **separate** gains for the translation of a
  reference point (the marker's LED centroid, whose noise does not include the rotation noise
  × lever) — split across and along the camera's viewing ray, where the stereo noise is ~6×
  larger — and for the orientation (much smaller gain: the jaw's rotation is nearly constant);
  the first frames use the growing-memory (least-squares line fit) gains
  ``α_k = 2(2k+1)/((k+1)(k+2))``, ``β_k = 6/((k+1)(k+2))`` until they fall to the steady
  values.  A manoeuvre detector (an exponential average of the innovations normalised by the
  measurement's σ, beyond ``maneuver_threshold``) raises the translation gain to
  ``maneuver_alpha`` while the jaw jerks, so a sudden move is followed within a few frames.  :meth:`PoseFilter.predict`
  extrapolates to the query time with the estimated velocity (latency compensation).
* :class:`StaticPoseMean` — the camera in the robot base, re-estimated every frame from the
  tool marker: a fading-memory mean (chordal for the rotation) with time constant ``tau``.

Rotation increments use the rotation vector (``log``/``exp`` of SO(3)).  Units: m, rad, s.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from planning.errors import InputError
from planning.se3 import Array, as_array, orthonormalize


def log3(R: Array) -> Array:
    """Rotation vector [rad] of a rotation matrix (stable near 0; not used near π)."""
    c = max(-1.0, min(1.0, (float(R[0, 0] + R[1, 1] + R[2, 2]) - 1.0) / 2.0))
    th = math.acos(c)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-9:
        return 0.5 * w
    return w * (th / (2.0 * math.sin(th)))


def exp3(w: Array) -> Array:
    """Rotation matrix of a rotation vector [rad] (Rodrigues, scalar arithmetic)."""
    x, y, z = w.tolist() if isinstance(w, np.ndarray) else (float(v) for v in w)
    th = math.sqrt(x * x + y * y + z * z)
    if th < 1e-12:
        return np.array([[1.0, -z, y], [z, 1.0, -x], [-y, x, 1.0]])
    kx, ky, kz = x / th, y / th, z / th
    s, c = math.sin(th), math.cos(th)
    v = 1.0 - c
    return np.array(
        [
            [c + kx * kx * v, kx * ky * v - kz * s, kx * kz * v + ky * s],
            [ky * kx * v + kz * s, c + ky * ky * v, ky * kz * v - kx * s],
            [kz * kx * v - ky * s, kz * ky * v + kx * s, c + kz * kz * v],
        ]
    )


def benedict_bordner(alpha: float) -> float:
    """The β of a critically damped α-β filter for a given α (Benedict–Bordner)."""
    return alpha * alpha / (2.0 - alpha)


def _gain(value: float, name: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and 0.0 < v <= 1.0):
        raise InputError(field=name, value=value, expected="a gain in (0, 1]")
    return v


class VarianceRatio(NamedTuple):
    """Variance of a :class:`PoseFilter` estimate over one measurement's variance (unitless,
    white measurement noise, no manoeuvre): ``lateral`` (across the ray), ``ray`` (along it)
    and ``rotation``.  1 = no better than the raw measurement."""

    lateral: float
    ray: float
    rotation: float


class _Variance:
    """The 2×2 covariance (position, rate) of one α-β channel for unit measurement variance,
    propagated through the gains actually used (Joseph form, valid for any gains):
    ``P ← (I − K H) F P Fᵀ (I − K H)ᵀ + K Kᵀ`` with ``F = [[1, dt], [0, 1]]``,
    ``K = (α, β/dt)``, ``H = (1, 0)``."""

    __slots__ = ("p11", "p12", "p22")

    def __init__(self) -> None:
        self.p11, self.p12, self.p22 = 1.0, 0.0, math.inf  # one measurement, no rate yet

    def update(self, a: float, b: float, dt: float) -> None:
        if math.isinf(self.p22):  # second measurement: two-point difference (a = b = 1)
            self.p11, self.p12, self.p22 = 1.0, 1.0 / dt, 2.0 / (dt * dt)
            return
        m11 = self.p11 + 2.0 * dt * self.p12 + dt * dt * self.p22
        m12 = self.p12 + dt * self.p22
        m22 = self.p22
        k1, k2 = a, b / dt
        # (I − K H) M (I − K H)ᵀ with I − K H = [[1 − k1, 0], [−k2, 1]], then + K Kᵀ
        n11 = (1.0 - k1) ** 2 * m11
        n12 = (1.0 - k1) * (m12 - k2 * m11)
        n22 = k2 * k2 * m11 - 2.0 * k2 * m12 + m22
        self.p11, self.p12, self.p22 = n11 + k1 * k1, n12 + k1 * k2, n22 + k2 * k2

    def at(self, h: float) -> float:
        """Variance of the estimate extrapolated by ``h`` [s]."""
        if h == 0.0:
            return self.p11
        return self.p11 + 2.0 * h * self.p12 + h * h * self.p22


class PoseFilter:
    """α-β filter of a pose ``T_ref_body`` (module docstring).

    Parameters
    ----------
    alpha_translation: steady gain (0, 1] of the reference point across the measurement's
        viewing ray (or in every direction when no ray is given).
    alpha_ray: steady gain along the ray (default = ``alpha_translation``): a stereo camera's
        noise is ~6× larger along the ray, so a smaller gain there (module docstring).
    alpha_rotation: steady gain of the orientation.  β by Benedict–Bordner for each.
    point: reference point in the body frame [m] whose position is filtered (e.g. the
        marker's LED centroid).
    maneuver_threshold: innovation level that flags a manoeuvre — the norm [σ] of an
        exponential average (weight 0.5) of the innovations normalised by the measurement's
        σ (when :meth:`update` gets ``sigma``), else the norm [m] of the raw average
        (0 = never).
    maneuver_alpha: translation gain while manoeuvring (the position catches up; the
        velocity gain stays, so the filter does not overshoot after the jerk).
    max_gap: [s] without a measurement after which the filter restarts.
    """

    def __init__(
        self,
        alpha_translation: float = 0.1,
        alpha_rotation: float = 0.005,
        point: ArrayLike = (0.0, 0.0, 0.0),
        maneuver_threshold: float = 0.0,
        maneuver_alpha: float = 0.5,
        max_gap: float = 0.5,
        alpha_ray: float | None = None,
    ) -> None:
        self.alpha_p = _gain(alpha_translation, "alpha_translation")
        self.alpha_ray = self.alpha_p if alpha_ray is None else _gain(alpha_ray, "alpha_ray")
        self.alpha_r = _gain(alpha_rotation, "alpha_rotation")
        self.beta_p = benedict_bordner(self.alpha_p)
        self.beta_ray = benedict_bordner(self.alpha_ray)
        self.beta_r = benedict_bordner(self.alpha_r)
        self.maneuver_alpha = _gain(maneuver_alpha, "maneuver_alpha")
        if not (math.isfinite(maneuver_threshold) and maneuver_threshold >= 0):
            raise InputError(field="maneuver_threshold", value=maneuver_threshold, expected="≥ 0")
        self.maneuver_threshold = float(maneuver_threshold)
        self.max_gap = float(max_gap)
        self.point = as_array(point, (3,), "point")
        self.maneuvers = 0
        self.reset()

    def reset(self) -> None:
        """Forget everything (the next measurement starts the filter)."""
        self.n = 0
        self.t = -math.inf
        self.c = np.zeros(3)  # reference point [m]
        self.v = np.zeros(3)  # its velocity [m/s]
        self.R = np.eye(3)
        self.w = np.zeros(3)  # angular velocity [rad/s] (parent frame)
        self._innov = np.zeros(3)
        self.maneuvering = False
        self._var = (_Variance(), _Variance(), _Variance())  # lateral, ray, rotation

    @property
    def initialized(self) -> bool:
        return self.n > 0

    def update(
        self,
        T_ref_body: Array,
        t: float,
        ray: Array | None = None,
        sigma: tuple[float, float] | None = None,
    ) -> None:
        """Fold in a measured pose at time ``t`` [s] (measurements in time order).

        ``ray``: unit viewing direction (parent frame) of the reference point;
        ``sigma``: its measurement σ across and along the ray [m] (manoeuvre test)."""
        R_m = T_ref_body[:3, :3]
        c_m = R_m @ self.point + T_ref_body[:3, 3]
        dt = t - self.t
        if self.n == 0 or dt > self.max_gap or dt <= 0.0:
            if dt <= 0.0 and self.n > 0:
                return  # a repeated or out-of-order frame
            self.reset()
            self.c, self.R, self.t, self.n = c_m.copy(), R_m.copy(), t, 1
            return
        k = self.n
        a_ls = 2.0 * (2 * k + 1) / ((k + 1) * (k + 2))
        b_ls = 6.0 / ((k + 1) * (k + 2))
        # translation: innovation split across / along the ray
        c_pred = self.c + self.v * dt
        r = c_m - c_pred
        if ray is not None:
            u = np.asarray(ray, dtype=float)
            r_ray = (r @ u) * u
            r_lat = r - r_ray
        else:
            r_ray, r_lat = np.zeros(3), r
        if sigma is not None:
            z = r_lat / sigma[0] + r_ray / sigma[1]
        else:
            z = r
        self._innov = 0.5 * self._innov + 0.5 * z
        self.maneuvering = bool(
            self.maneuver_threshold > 0
            and float(np.linalg.norm(self._innov)) > self.maneuver_threshold
        )
        self.maneuvers += self.maneuvering
        boost = self.maneuver_alpha if self.maneuvering else 0.0
        a_l = max(self.alpha_p, a_ls, boost)
        a_r_ = max(self.alpha_ray, a_ls, boost)
        b_l = max(self.beta_p, b_ls)
        b_r_ = max(self.beta_ray, b_ls)
        self._var[0].update(a_l, b_l, dt)
        self._var[1].update(a_r_, b_r_, dt)
        self.c = c_pred + a_l * r_lat + a_r_ * r_ray
        self.v = self.v + (b_l * r_lat + b_r_ * r_ray) / dt
        # rotation (increments in the parent frame)
        R_pred = exp3(self.w * dt) @ self.R
        e = log3(R_m @ R_pred.T)
        a_rot = max(self.alpha_r, a_ls)
        b_rot = max(self.beta_r, b_ls)
        self.R = orthonormalize(exp3(a_rot * e) @ R_pred)
        self.w = self.w + (b_rot / dt) * e
        self._var[2].update(a_rot, b_rot, dt)
        self.t = t
        self.n += 1

    def variance_ratio(self, t: float | None = None) -> VarianceRatio:
        """How much the estimate (extrapolated to ``t`` [s]; default the last measurement)
        reduces a measurement's variance, per channel (:class:`VarianceRatio`).  Exact for
        white measurement noise and the gains used, including the growing-memory start; a
        manoeuvre or a motion the model does not follow adds lag that this does not
        include (the campaign's coverage measures it)."""
        if not self.n:
            return VarianceRatio(math.inf, math.inf, math.inf)
        h = 0.0 if t is None else max(0.0, t - self.t)
        return VarianceRatio(*(v.at(h) for v in self._var))

    def predict(self, t: float) -> Array:
        """The pose ``T_ref_body`` extrapolated to ``t`` [s] (4×4)."""
        dt = t - self.t if self.n else 0.0
        R = exp3(self.w * dt) @ self.R if dt else self.R
        c = self.c + self.v * dt
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = c - R @ self.point
        return T

    def twist(self, point_ref: ArrayLike | None = None) -> tuple[Array, Array]:
        """``(v, ω)``: velocity [m/s] of ``point_ref`` (parent frame; default the reference
        point) and angular velocity [rad/s], both in the parent frame."""
        if point_ref is None:
            return self.v.copy(), self.w.copy()
        p = np.asarray(point_ref, dtype=float)
        return self.v + np.cross(self.w, p - self.c), self.w.copy()


class StaticPoseMean:
    """Fading-memory mean of a static pose with time constant ``tau`` [s] (``inf`` = plain
    running mean).  ``prior`` (4×4) counts as ``prior_weight`` [s] of measurements."""

    def __init__(
        self, tau: float = 5.0, prior: Array | None = None, prior_weight: float = 0.0
    ) -> None:
        if not (tau > 0):
            raise InputError(field="tau", value=tau, expected="> 0 s (inf = running mean)")
        self.tau = float(tau)
        self.weight = 0.0
        self._Rsum = np.zeros((3, 3))
        self._psum = np.zeros(3)
        self.t = -math.inf
        self.n = 0
        self._value: Array | None = None
        if prior is not None and prior_weight > 0:
            self.weight = float(prior_weight)
            self._Rsum = prior[:3, :3] * self.weight
            self._psum = prior[:3, 3] * self.weight

    @property
    def initialized(self) -> bool:
        return self.weight > 0

    def update(self, T: Array, t: float, dt: float) -> None:
        """Fold in a measurement at ``t`` [s] worth ``dt`` [s] (one frame period)."""
        if math.isfinite(self.tau) and math.isfinite(self.t):
            decay = math.exp(-max(0.0, t - self.t) / self.tau)
            self.weight *= decay
            self._Rsum *= decay
            self._psum *= decay
        self.weight += dt
        self._Rsum += dt * T[:3, :3]
        self._psum += dt * T[:3, 3]
        self.t = t
        self.n += 1
        self._value = None

    @property
    def value(self) -> Array:
        """The mean pose (4×4, do not modify); identity before any measurement."""
        if self._value is None:
            T = np.eye(4)
            if self.weight > 0:
                T[:3, :3] = orthonormalize(self._Rsum)
                T[:3, 3] = self._psum / self.weight
            self._value = T
        return self._value


__all__ = [
    "PoseFilter",
    "StaticPoseMean",
    "VarianceRatio",
    "benedict_bordner",
    "exp3",
    "log3",
]
