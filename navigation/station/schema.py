"""The station's WebSocket messages: what the server sends and the page reads.

Two message types, JSON objects with ``"type"`` and ``"v"`` (:data:`SCHEMA_VERSION`):

* ``hello`` — once per connection: the static scene (:mod:`navigation.station.scene`), the
  banner thresholds and the marker roles;
* ``frame`` — every tracking frame (camera rate; a slow client gets only the newest):
  ``seq``, ``t_s`` (source clock), ``sent_unix_ms``, ``loop_hz``, ``step`` (the procedure
  step), ``guidance`` (``status``, ``valid``, ``lateral_mm``, ``angle_deg``, ``depth_mm``,
  ``remaining_mm``, ``age_ms``, ``tip_path_mm`` [x, y, z] in the path frame,
  ``apex_xy_mm`` where the drill line meets the apex plane, ``tip_ct_mm`` and
  ``axis_ct`` for the views — the figures ``null`` without both poses), ``banner``
  (``state``, ``text``), ``zone``, ``markers`` (``role``, ``name``, ``status``,
  ``age_ms``, ``stale``), ``uncertainty`` (the tip's predicted 95 % bounds,
  :class:`TipBounds`: ``lateral_95_mm``, ``depth_95_mm``, ``rms_mm`` and the lateral 95 %
  ellipse ``ellipse_mm`` [semi-major, semi-minor] at ``ellipse_deg`` from the path's x axis
  towards y; ``null`` without an uncertainty model or a pose) and ``robot`` (robot mode: the
  supervisor's ``state``, ``cause``, ``operator_hold`` and the ``commands`` available;
  ``null`` in freehand mode).

The client answers every ``frame`` with ``{"type": "ack", "seq": n}`` once it has shown it
(the server's flow control, :mod:`navigation.station.server`).  In robot mode it may send
``{"type": "command", "id": n, "command": "hold" | "estop" | "abort" | "ack" | "start"}``; the server
answers that client with ``{"type": "command_result", "id": n, "command", "ok", "message",
"robot"}``: the supervisor's state *after* the command (:mod:`navigation.station.control`).

Inside the code everything is SI (:class:`FrameState`, metres, radians, seconds); the
conversion to millimetres and degrees happens only in :func:`frame_message`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from navigation.guidance.banner import BannerConfig, TrackState, Zone
from planning.errors import InputError
from planning.se3 import Array

SCHEMA_VERSION = 1
MM = 1e-3
#: Decimals of millimetre / degree figures in the messages (the page shows one).
DECIMALS = 3

FIGURE_KEYS = ("lateral_mm", "angle_deg", "depth_mm", "remaining_mm")


@dataclass(frozen=True)
class MarkerView:
    """One marker's status this frame: ``age`` [s] since it was last seen with a pose
    (``None``: never), ``stale`` when that is longer than the guidance's largest age."""

    role: str
    name: str
    status: str
    age: float | None
    stale: bool


@dataclass(frozen=True)
class TipBounds:
    """The tip's predicted 95 % bounds for one frame [m, rad] (from
    :class:`~navigation.guidance.uncertainty.TipUncertainty`): ``lateral_95`` (the radius
    along the lateral ellipse's major axis), ``depth_95`` (± along the planned axis), ``rms``
    (3-D), and the lateral 95 % ellipse: semi-axes ``ellipse_axes`` (major, minor) with the
    major axis at ``ellipse_angle`` from the path's x towards its y axis."""

    lateral_95: float
    depth_95: float
    rms: float
    ellipse_axes: tuple[float, float]
    ellipse_angle: float


@dataclass(frozen=True)
class FrameState:
    """One frame of the station, SI units (module docstring for the fields)."""

    seq: int
    t: float
    loop_hz: float | None
    step: str | None
    status: str
    valid: bool
    lateral: float | None
    angle: float | None
    depth: float | None
    remaining: float | None
    age: float | None
    tip_path: Array | None
    apex_xy: Array | None
    tip_ct: Array | None
    axis_ct: Array | None
    banner: TrackState
    zone: Zone | None
    markers: tuple[MarkerView, ...]
    uncertainty: TipBounds | None = None
    robot: Mapping[str, Any] | None = None


def _mm(v: float | None) -> float | None:
    return None if v is None else round(float(v) / MM, DECIMALS)


def _vec_mm(v: Array | None) -> list[float] | None:
    return None if v is None else [round(float(x) / MM, DECIMALS) for x in v]


def _bounds(u: TipBounds | None) -> dict[str, Any] | None:
    if u is None:
        return None
    return {
        "lateral_95_mm": _mm(u.lateral_95),
        "depth_95_mm": _mm(u.depth_95),
        "rms_mm": _mm(u.rms),
        "ellipse_mm": [_mm(u.ellipse_axes[0]), _mm(u.ellipse_axes[1])],
        "ellipse_deg": round(math.degrees(u.ellipse_angle), 2),
    }


def frame_message(fs: FrameState, sent_unix_ms: float) -> dict[str, Any]:
    """The ``frame`` message of ``fs`` (mm, degrees, ms)."""
    g: dict[str, Any] = {
        "status": fs.status,
        "valid": fs.valid,
        "lateral_mm": _mm(fs.lateral),
        "angle_deg": None if fs.angle is None else round(math.degrees(fs.angle), DECIMALS),
        "depth_mm": _mm(fs.depth),
        "remaining_mm": _mm(fs.remaining),
        "age_ms": None if fs.age is None else round(fs.age * 1000.0, 1),
        "tip_path_mm": _vec_mm(fs.tip_path),
        "apex_xy_mm": _vec_mm(fs.apex_xy),
        "tip_ct_mm": _vec_mm(fs.tip_ct),
        "axis_ct": None if fs.axis_ct is None else [round(float(x), 6) for x in fs.axis_ct],
    }
    return {
        "type": "frame",
        "v": SCHEMA_VERSION,
        "seq": int(fs.seq),
        "t_s": round(float(fs.t), 4),
        "sent_unix_ms": round(float(sent_unix_ms), 1),
        "loop_hz": None if fs.loop_hz is None else round(float(fs.loop_hz), 2),
        "step": fs.step,
        "guidance": g,
        "banner": {"state": fs.banner.value, "text": fs.banner.text},
        "zone": None if fs.zone is None else fs.zone.value,
        "markers": [
            {
                "role": m.role,
                "name": m.name,
                "status": m.status,
                "age_ms": None if m.age is None else round(m.age * 1000.0, 1),
                "stale": bool(m.stale),
            }
            for m in fs.markers
        ],
        "uncertainty": _bounds(fs.uncertainty),
        "robot": None if fs.robot is None else dict(fs.robot),
    }


def hello_message(
    scene: Mapping[str, Any] | None,
    roles: Mapping[str, str],
    banner: BannerConfig,
    *,
    mode: str = "freehand",
    source: str = "",
    max_age: float = 0.050,
) -> dict[str, Any]:
    """The ``hello`` message: ``scene`` (:meth:`StationScene.message_body`, or ``None``
    without a plan and CT), marker ``roles``, the banner thresholds in mm/degrees."""
    return {
        "type": "hello",
        "v": SCHEMA_VERSION,
        "mode": mode,
        "source": source,
        "roles": dict(roles),
        "max_age_ms": round(max_age * 1000.0, 1),
        "thresholds": {
            "enter_lateral_mm": banner.enter_lateral / MM,
            "exit_lateral_mm": banner.exit_lateral / MM,
            "enter_angle_deg": math.degrees(banner.enter_angle),
            "exit_angle_deg": math.degrees(banner.exit_angle),
            "near_mm": banner.near / MM,
            "target_zone_mm": banner.target_zone / MM,
            "dwell_s": banner.dwell,
        },
        "scene": None if scene is None else dict(scene),
    }


def _need(d: Mapping[str, Any], key: str, types: type | tuple[type, ...], where: str) -> Any:
    if key not in d:
        raise InputError(field=f"{where}.{key}", value="absent", expected="present")
    v = d[key]
    if not isinstance(v, types) or (isinstance(v, bool) and bool not in _tuple(types)):
        raise InputError(field=f"{where}.{key}", value=v, expected=f"of type {types}")
    return v


def _tuple(t: type | tuple[type, ...]) -> tuple[type, ...]:
    return t if isinstance(t, tuple) else (t,)


def _number_or_none(d: Mapping[str, Any], key: str, where: str) -> None:
    v = _need(d, key, (int, float, type(None)), where)
    if v is not None and not math.isfinite(v):
        raise InputError(field=f"{where}.{key}", value=v, expected="a finite number or null")


def validate_message(msg: Mapping[str, Any]) -> str:
    """Check a message against the schema; returns its type, raises
    :class:`~planning.errors.InputError` naming the first field at fault."""
    if not isinstance(msg, Mapping):
        raise InputError(field="message", value=type(msg).__name__, expected="a JSON object")
    kind = _need(msg, "type", str, "message")
    if _need(msg, "v", int, kind) != SCHEMA_VERSION:
        raise InputError(field=f"{kind}.v", value=msg["v"], expected=str(SCHEMA_VERSION))
    if kind == "hello":
        _need(msg, "roles", dict, kind)
        _need(msg, "thresholds", dict, kind)
        scene = _need(msg, "scene", (dict, type(None)), kind)
        if scene is not None:
            for key in ("plan", "slices", "surface_mm", "views"):
                _need(scene, key, (dict, list), "hello.scene")
        return kind
    if kind != "frame":
        raise InputError(field="message.type", value=kind, expected="hello or frame")
    _need(msg, "seq", int, kind)
    _number_or_none(msg, "t_s", kind)
    _number_or_none(msg, "loop_hz", kind)
    _need(msg, "step", (str, type(None)), kind)
    g = _need(msg, "guidance", dict, kind)
    _need(g, "status", str, "frame.guidance")
    _need(g, "valid", bool, "frame.guidance")
    for key in (*FIGURE_KEYS, "age_ms"):
        _number_or_none(g, key, "frame.guidance")
    for key in ("tip_path_mm", "tip_ct_mm", "axis_ct", "apex_xy_mm"):
        v = _need(g, key, (list, type(None)), "frame.guidance")
        n = 2 if key == "apex_xy_mm" else 3
        if v is not None and (len(v) != n or not all(isinstance(x, (int, float)) for x in v)):
            raise InputError(field=f"frame.guidance.{key}", value=v, expected=f"{n} numbers")
    if g["valid"] and any(g[k] is None for k in FIGURE_KEYS):
        raise InputError(field="frame.guidance", value=g, expected="figures when valid")
    b = _need(msg, "banner", dict, kind)
    if _need(b, "state", str, "frame.banner") not in {s.value for s in TrackState}:
        raise InputError(field="frame.banner.state", value=b["state"], expected="a TrackState")
    zone = _need(msg, "zone", (str, type(None)), kind)
    if zone is not None and zone not in {z.value for z in Zone}:
        raise InputError(field="frame.zone", value=zone, expected="a Zone or null")
    markers: Sequence[Any] = _need(msg, "markers", list, kind)
    for i, m in enumerate(markers):
        where = f"frame.markers[{i}]"
        if not isinstance(m, dict):
            raise InputError(field=where, value=m, expected="an object")
        for key in ("role", "name", "status"):
            _need(m, key, str, where)
        _number_or_none(m, "age_ms", where)
        _need(m, "stale", bool, where)
    u = msg.get("uncertainty")
    if u is not None:
        if not isinstance(u, dict):
            raise InputError(field="frame.uncertainty", value=u, expected="an object or null")
        for key in ("lateral_95_mm", "depth_95_mm", "rms_mm", "ellipse_deg"):
            _number_or_none(u, key, "frame.uncertainty")
        e = _need(u, "ellipse_mm", list, "frame.uncertainty")
        if len(e) != 2 or not all(isinstance(x, (int, float)) and x >= 0 for x in e):
            raise InputError(
                field="frame.uncertainty.ellipse_mm", value=e, expected="2 numbers ≥ 0"
            )
    r = msg.get("robot")
    if r is not None:
        if not isinstance(r, dict):
            raise InputError(field="frame.robot", value=r, expected="an object or null")
        _need(r, "state", str, "frame.robot")
        _need(r, "cause", (str, type(None)), "frame.robot")
    return kind


__all__ = [
    "FIGURE_KEYS",
    "SCHEMA_VERSION",
    "FrameState",
    "MarkerView",
    "TipBounds",
    "frame_message",
    "hello_message",
    "validate_message",
]
