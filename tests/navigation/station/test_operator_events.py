"""The page's operator events as JSON: every event round-trips to the dataclass the CLI
builds, and every bad message is refused with the key, the value and what was expected."""

from __future__ import annotations

import json
import math

import pytest

from navigation.procedure import events as ev
from navigation.station.operator_events import (
    EVENTS,
    MAX_MESSAGE,
    decode,
    event_to_json,
    is_event_message,
    parse_event,
)
from planning.errors import InputError
from planning.patient import PatientInfo

EXAMPLES = [
    ev.InstallPatientMarker("clamp A"),
    ev.EnterPatient(PatientInfo("MRN-7", sex="F")),
    ev.RecogniseMarker(ev.Role.PATIENT),
    ev.RecogniseMarker(ev.Role.DIGITIZER),
    ev.StartPivot(ev.Role.TOOL, math.radians(32.0)),
    ev.StartPivot(ev.Role.DIGITIZER),
    ev.FinishPivot(),
    ev.StartSpin(),
    ev.FinishSpin(),
    ev.CapturePLM("PLM2"),
    ev.AcceptRegistration(),
    ev.Cancel(),
]


@pytest.mark.parametrize("event", EXAMPLES, ids=lambda e: type(e).__name__)
def test_every_event_round_trips_through_json(event) -> None:
    text = json.dumps(event_to_json(event))
    back = parse_event(decode(text))
    assert type(back) is type(event)
    if isinstance(event, ev.StartPivot) and event.target_spread is not None:
        assert back.role is event.role and math.isclose(back.target_spread, event.target_spread)
    else:
        assert back == event


def test_defaults_and_units() -> None:
    assert parse_event({"type": "InstallPatientMarker"}) == ev.InstallPatientMarker("stent clamp")
    p = parse_event({"type": "StartPivot", "role": "digitizer", "target_spread_deg": 30})
    assert p.role is ev.Role.DIGITIZER and math.isclose(p.target_spread, math.radians(30.0))
    assert set(EVENTS) == {type(e).__name__ for e in EXAMPLES}
    assert is_event_message({"type": "CapturePLM"}) and not is_event_message({"type": "ack"})
    assert not is_event_message(["CapturePLM"])


@pytest.mark.parametrize(
    ("msg", "match"),
    [
        ({}, "event type: got None, expected one of InstallPatientMarker"),
        ({"type": "Drill"}, "event type: got Drill"),
        ({"type": "CapturePLM"}, "CapturePLM.name: got missing, expected the keys name"),
        ({"type": "CapturePLM", "name": ""}, "CapturePLM.name: got .*non-empty string"),
        ({"type": "CapturePLM", "name": 3}, "CapturePLM.name: got 3"),
        ({"type": "FinishPivot", "role": "tool"}, "FinishPivot.role: got unknown key, expected only the keys none"),
        ({"type": "StartPivot", "role": "tool", "spread": 3}, "StartPivot.spread: got unknown key, expected only the keys role, target_spread_deg"),
        ({"type": "RecogniseMarker", "role": "robot"}, "RecogniseMarker.role: got robot, expected patient or digitizer or tool"),
        ({"type": "StartPivot", "role": "patient"}, "StartPivot.role: got patient, expected digitizer or tool"),
        ({"type": "StartPivot", "role": "tool", "target_spread_deg": 75}, r"target_spread_deg: got 75, expected a number of degrees in \(0, 60\)"),
        ({"type": "StartPivot", "role": "tool", "target_spread_deg": True}, "target_spread_deg: got True"),
        ({"type": "StartPivot", "role": "tool", "target_spread_deg": "30"}, "target_spread_deg: got 30"),
        ({"type": "InstallPatientMarker", "mount": "x" * 201}, "InstallPatientMarker.mount"),
        ({"type": "EnterPatient", "patient": {"name": "Roe"}}, "EnterPatient.patient.patient_id"),
        ({"type": "EnterPatient", "patient": "MRN-7"}, "EnterPatient.patient: got str, expected a JSON object"),
        ({"type": "EnterPatient", "patient": {"patient_id": "P", "sex": "Q"}}, "sex"),
    ],
)  # fmt: skip
def test_bad_events_are_named(msg, match) -> None:
    with pytest.raises(InputError, match=match):
        parse_event(msg)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("not json", "message: got not json, expected a JSON object"),
        ("[1, 2]", "message: got list, expected a JSON object"),
        ("x" * (MAX_MESSAGE + 1), f"message: got {MAX_MESSAGE + 1} characters"),
        (b"{}", "message: got bytes, expected JSON text"),
    ],
)
def test_bad_messages_are_named(text, match) -> None:
    with pytest.raises(InputError, match=match):
        decode(text)


def test_a_non_event_is_refused_by_the_writer() -> None:
    with pytest.raises(InputError, match="event: got str"):
        parse_event("CapturePLM")
    with pytest.raises(InputError, match="event: got int, expected one of"):
        event_to_json(3)
