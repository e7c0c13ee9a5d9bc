"""Guidance figures from the drill tip in the planned path frame (paper II.A, Fig. 2).

With ``T_path_tip`` from :mod:`navigation.guidance.chain` and the tip at ``(x, y, z)`` in ``path``
(origin at the planned entry, z toward the apex, apex at ``(0, 0, D)``, ``D`` the planned
depth) [m], [rad]:

* ``lateral = √(x² + y²)`` — the tip's distance from the planned axis;
* ``depth = z``; ``remaining = D − z`` (negative when drilled too deep);
* ``angle = acos(z_tip · z_path)`` — between the drill axis and the planned axis;
* ``apex_deviation = ‖tip − apex‖`` — the tip's distance from the planned apex (the apex
  error when the tip is at depth);
* ``apex_lateral`` — where the drill line reaches the apex plane ``z = D``: its distance from
  the planned apex (where the drill would end up if continued on its axis); ``entry_lateral``
  likewise at the entry plane ``z = 0``.  ``None`` when the drill is not pointing toward the
  apex side (angle ≥ 90°).

Guidance is *valid* only when both markers have a pose with an accepted status (default ok
or partial) and neither pose is older than ``max_age`` (default 50 ms); otherwise
:class:`GuidanceStatus` says why, and the figures are ``None`` when a pose is missing.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable, Mapping
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from navigation.guidance.chain import TransformChain
from navigation.markers.pose import MarkerPose, MarkerStatus, parse_statuses
from planning import se3
from planning.errors import InputError
from planning.se3 import Array

#: Default largest age [s] of a pose for guidance to be valid.
DEFAULT_MAX_AGE = 0.050


class GuidanceStatus(str, enum.Enum):
    """Why guidance is (in)valid; only ``OK`` is valid."""

    OK = "ok"
    STALE = "stale"  #: a pose is older than max_age
    DEGRADED = "degraded"  #: a pose exists but its status is not accepted (e.g. monocular)
    MISSING_PATIENT = "missing_patient"
    MISSING_TOOL = "missing_tool"
    MISSING_BOTH = "missing_both"


class Figures(NamedTuple):
    """Guidance figures [m], [rad] (module docstring)."""

    lateral: float
    depth: float
    remaining: float
    angle: float
    apex_deviation: float
    apex_lateral: float | None
    entry_lateral: float | None


class Guidance(NamedTuple):
    """One frame of guidance: ``status``, ``figures`` (``None`` without both poses),
    ``T_path_tip`` [m] and ``age`` [s] (of the older pose; ``None`` without both)."""

    status: GuidanceStatus
    figures: Figures | None
    T_path_tip: Array | None
    age: float | None

    @property
    def valid(self) -> bool:
        return self.status is GuidanceStatus.OK


def _line_at(tip: Array, axis: Array, z: float) -> float | None:
    """Distance from the path axis where the line ``tip + s·axis`` crosses the plane ``z``."""
    if axis[2] <= 1e-9:
        return None
    s = (z - tip[2]) / axis[2]
    x, y = tip[0] + s * axis[0], tip[1] + s * axis[1]
    return math.hypot(x, y)


def figures(T_path_tip: ArrayLike, planned_depth: float) -> Figures:
    """Guidance figures for a tip pose in ``path`` and the planned depth ``D`` [m] > 0."""
    T = se3.validate_transform(T_path_tip, "T_path_tip")
    if not (math.isfinite(planned_depth) and planned_depth > 0):
        raise InputError(field="planned_depth", value=planned_depth, expected="> 0 m")
    tip = T[:3, 3]
    axis = T[:3, 2]
    x, y, z = (float(v) for v in tip)
    apex = np.array([0.0, 0.0, planned_depth])
    return Figures(
        lateral=math.hypot(x, y),
        depth=z,
        remaining=planned_depth - z,
        angle=se3.angle_between(axis, (0.0, 0.0, 1.0)),
        apex_deviation=float(np.linalg.norm(tip - apex)),
        apex_lateral=_line_at(tip, axis, planned_depth),
        entry_lateral=_line_at(tip, axis, 0.0),
    )


class Guide:
    """Per-frame guidance: eq. 1 through ``chain``, then :func:`figures` and the status.

    Parameters
    ----------
    chain: the fixed transforms of eq. 1.
    planned_depth: planned drilling depth ``D`` [m] (entry → apex).
    max_age: largest pose age [s] for valid guidance (default 50 ms).
    accepted: marker statuses giving valid guidance (default ok and partial).
    """

    def __init__(
        self,
        chain: TransformChain,
        planned_depth: float,
        *,
        max_age: float = DEFAULT_MAX_AGE,
        accepted: Iterable[MarkerStatus | str] = (MarkerStatus.OK, MarkerStatus.PARTIAL),
    ) -> None:
        if not (math.isfinite(planned_depth) and planned_depth > 0):
            raise InputError(field="planned_depth", value=planned_depth, expected="> 0 m")
        if not (math.isfinite(max_age) and max_age > 0):
            raise InputError(field="max_age", value=max_age, expected="> 0 s")
        self.chain = chain
        self.planned_depth = float(planned_depth)
        self.max_age = float(max_age)
        self.accepted = parse_statuses(accepted)

    def update(self, patient: MarkerPose, tool: MarkerPose, now: float) -> Guidance:
        """Guidance at time ``now`` [s] from this frame's patient and tool marker poses."""
        for name, mp in (("patient", patient), ("tool", tool)):
            if not isinstance(mp, MarkerPose):
                raise InputError(field=name, value=type(mp).__name__, expected="a MarkerPose")
        if not math.isfinite(now):
            raise InputError(field="now", value=now, expected="a finite time [s]")
        if not patient.has_pose or not tool.has_pose:
            status = (
                GuidanceStatus.MISSING_BOTH
                if not (patient.has_pose or tool.has_pose)
                else GuidanceStatus.MISSING_PATIENT
                if not patient.has_pose
                else GuidanceStatus.MISSING_TOOL
            )
            return Guidance(status, None, None, None)
        T = self.chain.T_path_tip(patient.T_cam_marker, tool.T_cam_marker)
        age = now - min(patient.timestamp, tool.timestamp)
        if not (patient.is_fresh(now, self.max_age) and tool.is_fresh(now, self.max_age)):
            status = GuidanceStatus.STALE
        elif patient.status not in self.accepted or tool.status not in self.accepted:
            status = GuidanceStatus.DEGRADED
        else:
            status = GuidanceStatus.OK
        return Guidance(status, figures(T, self.planned_depth), T, age)


def guide_from_mm(chain_info: Mapping[str, Any] | None, field: str = "chain") -> Guide | None:
    """A :class:`Guide` from a chain description in file units — ``T_ct_path``,
    ``T_ct_patient``, ``T_tool_tip`` (4×4, mm) and ``planned_depth_mm``, as a recording or
    a scene stores it — or ``None`` without one.  Raises :class:`InputError` naming
    ``field`` when a key is missing or malformed."""
    if not chain_info:
        return None
    try:
        chain = TransformChain(
            *(se3.from_mm(chain_info[k]) for k in ("T_ct_path", "T_ct_patient", "T_tool_tip"))
        )
        return Guide(chain, float(chain_info["planned_depth_mm"]) / 1000.0)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(
            field=field,
            value=str(exc),
            expected="T_ct_path, T_ct_patient, T_tool_tip (4×4, mm) and planned_depth_mm",
        ) from None
