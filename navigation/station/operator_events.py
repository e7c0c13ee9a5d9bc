"""The operator events of :mod:`navigation.procedure.events` as the page sends them: JSON
objects ``{"type": NAME, ...}`` over the station's WebSocket.

``NAME`` is the event's class name; the other keys are its fields, in the file units of the
case (degrees for an angle)::

    {"type": "InstallPatientMarker", "mount": "stent clamp"}     mount optional
    {"type": "EnterPatient", "patient": {"patient_id": "...", ...}}   PatientInfo.from_dict
    {"type": "RecogniseMarker", "role": "patient" | "digitizer" | "tool"}
    {"type": "StartPivot", "role": "digitizer" | "tool", "target_spread_deg": 32}  optional
    {"type": "FinishPivot"} {"type": "StartSpin"} {"type": "FinishSpin"}
    {"type": "CapturePLM", "name": "PLM1"}
    {"type": "AcceptRegistration"} {"type": "Cancel"}

:func:`parse_event` turns one message into the event dataclass (the same object ``dentnav
case step`` builds from its flags) or raises :class:`~planning.errors.InputError` naming the
key, the value and what was expected; :func:`event_to_json` is its inverse.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

from navigation.procedure import events as ev
from planning.errors import DentnavError, InputError
from planning.patient import PatientInfo

#: Largest message accepted [characters] (an event is a few hundred).
MAX_MESSAGE = 8192

#: event name → (class, required keys, optional keys)
EVENTS: dict[str, tuple[type, tuple[str, ...], tuple[str, ...]]] = {
    "InstallPatientMarker": (ev.InstallPatientMarker, (), ("mount",)),
    "EnterPatient": (ev.EnterPatient, ("patient",), ()),
    "RecogniseMarker": (ev.RecogniseMarker, ("role",), ()),
    "StartPivot": (ev.StartPivot, ("role",), ("target_spread_deg",)),
    "FinishPivot": (ev.FinishPivot, (), ()),
    "StartSpin": (ev.StartSpin, (), ()),
    "FinishSpin": (ev.FinishSpin, (), ()),
    "CapturePLM": (ev.CapturePLM, ("name",), ()),
    "AcceptRegistration": (ev.AcceptRegistration, (), ()),
    "Cancel": (ev.Cancel, (), ()),
}
ROLES = tuple(r.value for r in ev.Role)


def is_event_message(msg: Any) -> bool:
    """Whether a decoded message claims to be an operator event (its ``type`` is one)."""
    return isinstance(msg, Mapping) and msg.get("type") in EVENTS


def decode(text: str) -> dict[str, Any]:
    """A client's text message as a JSON object (:class:`InputError` otherwise)."""
    if not isinstance(text, str):
        raise InputError(field="message", value=type(text).__name__, expected="JSON text")
    if len(text) > MAX_MESSAGE:
        raise InputError(field="message", value=f"{len(text)} characters",
                         expected=f"≤ {MAX_MESSAGE} characters")  # fmt: skip
    try:
        msg = json.loads(text)
    except ValueError:
        raise InputError(field="message", value=text[:40], expected="a JSON object") from None
    if not isinstance(msg, dict):
        raise InputError(field="message", value=type(msg).__name__, expected="a JSON object")
    return msg


def _text(msg: Mapping[str, Any], key: str, name: str, limit: int = 200) -> str:
    v = msg[key]
    if not isinstance(v, str) or not v.strip() or len(v) > limit:
        raise InputError(field=f"{name}.{key}", value=v,
                         expected=f"a non-empty string of ≤ {limit} characters")  # fmt: skip
    return v


def parse_event(msg: Mapping[str, Any]) -> ev.Event:
    """One decoded message → its :mod:`~navigation.procedure.events` event.

    Raises:
        InputError: no or an unknown ``type``, a missing or unknown key, or a bad value (a
            role that is not one, a spread outside 0–60°, a patient record that does not
            validate).
    """
    if not isinstance(msg, Mapping):
        raise InputError(field="event", value=type(msg).__name__, expected="a JSON object")
    name = msg.get("type")
    if name not in EVENTS:
        raise InputError(field="event type", value=name, expected="one of " + ", ".join(EVENTS))
    cls, required, optional = EVENTS[name]
    keys = set(msg) - {"type"}
    missing = [k for k in required if k not in keys]
    if missing:
        raise InputError(field=f"{name}.{missing[0]}", value="missing",
                         expected=f"the keys {', '.join(required)}")  # fmt: skip
    extra = sorted(keys - set(required) - set(optional))
    if extra:
        allowed = ", ".join((*required, *optional)) or "none"
        raise InputError(field=f"{name}.{extra[0]}", value="unknown key",
                         expected=f"only the keys {allowed}")  # fmt: skip
    if cls is ev.InstallPatientMarker:
        return ev.InstallPatientMarker(
            _text(msg, "mount", name) if "mount" in msg else "stent clamp"
        )
    if cls is ev.EnterPatient:
        try:
            return ev.EnterPatient(PatientInfo.from_dict(msg["patient"], f"{name}.patient"))
        except DentnavError as exc:  # a FileFormatError from the record checks: an input here
            raise InputError(str(exc)) from None
    if cls is ev.CapturePLM:
        return ev.CapturePLM(_text(msg, "name", name, 40))
    if cls in (ev.RecogniseMarker, ev.StartPivot):
        role = msg["role"]
        allowed = ROLES if cls is ev.RecogniseMarker else ("digitizer", "tool")
        if role not in allowed:
            raise InputError(field=f"{name}.role", value=role, expected=" or ".join(allowed))
        if cls is ev.RecogniseMarker:
            return ev.RecogniseMarker(ev.Role(role))
        spread = msg.get("target_spread_deg")
        if spread is not None:
            ok = isinstance(spread, int | float) and not isinstance(spread, bool)
            if not (ok and math.isfinite(spread) and 0 < spread < 60):
                raise InputError(field=f"{name}.target_spread_deg", value=spread,
                                 expected="a number of degrees in (0, 60)")  # fmt: skip
            spread = math.radians(float(spread))
        return ev.StartPivot(ev.Role(role), spread)
    return cls()


def event_to_json(event: ev.Event) -> dict[str, Any]:
    """The message of ``event`` (what the page sends; :func:`parse_event` reads it back)."""
    name = type(event).__name__
    if name not in EVENTS:
        raise InputError(field="event", value=name, expected="one of " + ", ".join(EVENTS))
    out: dict[str, Any] = {"type": name}
    if isinstance(event, ev.InstallPatientMarker):
        out["mount"] = event.mount
    elif isinstance(event, ev.EnterPatient):
        out["patient"] = event.patient.to_dict()
    elif isinstance(event, ev.RecogniseMarker | ev.StartPivot):
        out["role"] = ev.Role(event.role).value
        if isinstance(event, ev.StartPivot) and event.target_spread is not None:
            out["target_spread_deg"] = math.degrees(event.target_spread)
    elif isinstance(event, ev.CapturePLM):
        out["name"] = event.name
    return out


__all__ = ["EVENTS", "MAX_MESSAGE", "decode", "event_to_json", "is_event_message", "parse_event"]
