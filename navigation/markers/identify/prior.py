"""Continuity for the geometric identification: a marker's pose from earlier frames.

Some views are shared by two designs (the design checker's confusion classes, see
:mod:`navigation.markers.design`): with the default T/L/Seven and one random LED hidden per
marker, frame-by-frame identification names at best ≈ 77 % of them and must call the rest
ambiguous.  A :class:`PosePrior` per marker (its last pose and age, kept by
:class:`navigation.tracking.tracker.Tracker`) resolves them: among hypotheses that already passed
the gates, those within the motion bound of their marker's prior —

    ``|t − t_prior| ≤ prior_translation_m + prior_speed_m_s·age`` [m] and
    ``angle(R_priorᵀ R) ≤ prior_rotation_rad + prior_angular_speed_rad_s·age`` [rad]

(:class:`~navigation.markers.identify.config.IdentifyConfig`) — score ``prior_bonus`` more in the
global choice and may use ``prior_min_leds`` LEDs.  The pose itself is always fitted and
gated on the current frame's points; a prior never makes a failing fit pass.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np

from navigation.markers.geometry import MarkerGeometry
from navigation.markers.identify.config import IdentifyConfig
from planning.errors import InputError
from planning.se3 import Array, as_array


class PosePrior(NamedTuple):
    """What is known of a marker from earlier frames (continuity, see
    :meth:`navigation.markers.identify.identifier.Identifier.run`).

    ``T_cam_marker``: its last reported pose [m]; ``age``: time since that pose [s] (≥ 0).
    """

    T_cam_marker: Array
    age: float


class PriorArrays(NamedTuple):
    """Per-marker priors as arrays: valid (J,), R (J,3,3), t (J,3), translation bounds
    (J,) [m] and cosines (J,) of the largest rotation."""

    valid: Array
    R: Array
    t: Array
    max_dt: Array
    min_cos: Array


def check_priors(
    markers: Sequence[MarkerGeometry], prior: Mapping[str, PosePrior] | None
) -> dict[int, PosePrior]:
    """Validate ``prior`` (marker name → :class:`PosePrior`); returns marker index → prior
    for the markers of ``markers`` that have one (unknown names are ignored)."""
    out: dict[int, PosePrior] = {}
    if not prior:
        return out
    for j, m in enumerate(markers):
        p = prior.get(m.name)
        if p is None:
            continue
        if not isinstance(p, PosePrior):
            raise InputError(
                field=f"prior[{m.name!r}]", value=type(p).__name__, expected="a PosePrior"
            )
        age = float(p.age)
        if not (math.isfinite(age) and age >= 0):
            raise InputError(
                field=f"prior[{m.name!r}].age", value=p.age, expected="a finite age ≥ 0 [s]"
            )
        T = p.T_cam_marker
        if not (isinstance(T, np.ndarray) and T.shape == (4, 4) and np.isfinite(T).all()):
            as_array(T, (4, 4), f"prior[{m.name!r}].T_cam_marker")  # raises if malformed
        out[j] = p
    return out


def prior_arrays(priors: dict[int, PosePrior], n_markers: int, cfg: IdentifyConfig) -> PriorArrays:
    """The priors (from :func:`check_priors`) of ``n_markers`` markers as arrays, with
    their motion bounds from ``cfg`` (see the module docstring)."""
    J = n_markers
    valid = np.zeros(J, dtype=bool)
    R = np.tile(np.eye(3), (J, 1, 1))
    t = np.zeros((J, 3))
    max_dt = np.zeros(J)
    min_cos = np.ones(J)
    for j, p in priors.items():
        T = np.asarray(p.T_cam_marker, dtype=np.float64)
        age = float(p.age)
        valid[j] = True
        R[j], t[j] = T[:3, :3], T[:3, 3]
        max_dt[j] = cfg.prior_translation_m + cfg.prior_speed_m_s * age
        ang = cfg.prior_rotation_rad + cfg.prior_angular_speed_rad_s * age
        min_cos[j] = np.cos(min(ang, np.pi))
    return PriorArrays(valid, R, t, max_dt, min_cos)


def consistent(pri: PriorArrays, hj: Array, R: Array, t: Array) -> Array:
    """(H,) bools: hypotheses of markers ``hj`` (H,) with pose ``R`` (H,3,3), ``t`` (H,3)
    [m] within the motion bound of their marker's prior."""
    dt = np.linalg.norm(t - pri.t[hj], axis=1)
    cos = (np.einsum("hij,hij->h", pri.R[hj], R) - 1.0) * 0.5
    return pri.valid[hj] & (dt <= pri.max_dt[hj]) & (cos >= pri.min_cos[hj])


__all__ = ["PosePrior", "PriorArrays", "check_priors", "consistent", "prior_arrays"]
