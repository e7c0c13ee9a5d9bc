"""``dentnav navigate --procedure``: its flags are checked, the guidance switches to the
case's chain once the procedure is complete, and a case walked partly from the page's
events continues with ``dentnav case step`` (the same case files, the same events)."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from dentnav.cli import main
from dentnav.cli._navigate_procedure import check, guide_on_completion
from navigation.markers.geometry import default_marker
from navigation.station.procedure import StationProcedure
from navigation.station.state import StationState
from planning.case import Case
from planning.phantom import make_phantom


def _args(**kw) -> argparse.Namespace:
    base = dict(source=["sim"], case="/tmp/x", mode="freehand", procedure=True)
    return argparse.Namespace(**{**base, **kw})


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"case": None}, "--procedure: got no --case, expected --case DIR"),
        ({"source": ["replay", "r.dnrec"]}, "--procedure: got --source replay --mode freehand"),
        ({"mode": "robot"}, "expected --source sim --mode freehand"),
    ],
)
def test_bad_flags_are_named(kw, match) -> None:
    from planning.errors import InputError

    with pytest.raises(InputError, match=match):
        check(_args(**kw))
    check(_args(procedure=False, case=None))  # not asked: nothing to check


def test_the_cli_refuses_procedure_without_a_case(capsys) -> None:
    assert main(["navigate", "--procedure", "--port", "0", "--duration", "1"]) == 2
    assert "--procedure: got no --case" in capsys.readouterr().err


@pytest.fixture
def case(tmp_path):
    return Case.create(tmp_path / "case", plan=make_phantom().plan)


def test_the_page_then_the_cli_walk_one_case(case, capsys) -> None:
    markers = {
        r: default_marker(n) for r, n in {"patient": "L", "digitizer": "Seven", "tool": "T"}.items()
    }
    proc = StationProcedure(case, markers)
    for msg in ({"type": "InstallPatientMarker", "mount": "clamp B"},
                {"type": "EnterPatient", "patient": {"patient_id": "MRN-9", "sex": "M"}}):  # fmt: skip
        out, reply = proc.on_text(json.dumps(msg))
        assert reply is None and out["done"] is not None
    code = main(["case", "step", str(case.directory), "--source", "sim", "--quick"])
    lines = capsys.readouterr().out.splitlines()
    assert code == 0 and lines[0].startswith("✓  3 Recognise the patient marker"), lines
    again = Case.open(case.directory)
    assert again.result("install_patient_marker")["mount"] == "clamp B"
    assert again.patient.sex == "M" and again.next_step.id == "recognise_digitizer_marker"


def test_the_guidance_switches_to_the_case_once_complete(case, monkeypatch) -> None:
    from navigation.guidance.chain import TransformChain

    T = np.eye(4)
    T[:3, 3] = (0.01, 0.02, 0.03)
    chain = TransformChain(case.plan.T_ct_path(), T, np.eye(4))
    monkeypatch.setattr("navigation.procedure.runner.chain_from_case", lambda c: chain)
    state = StationState({"tool": "T", "patient": "L"})
    switch = guide_on_completion(state, case)
    assert state.guide is None  # pending: unchanged
    monkeypatch.setattr(type(case), "next_step", property(lambda self: None))
    switch()
    assert state.navigator is None and state.guide.chain is chain
    assert state.guide.planned_depth == pytest.approx(case.plan.implant().drill_depth)
