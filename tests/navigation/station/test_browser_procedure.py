"""The procedure walked from the page in headless Chromium (sim, ``--procedure --quick``):
the buttons send the operator events, the simulated hands do what the page asks, and the
page's figures (pivot poses and RMS, jitter, FRE, predicted TRE) equal what the session
saved to the case, within the page's rounding.  Nothing about speed.  Skips without
Chromium, except under ``CI=true`` (see ``test_browser.py``)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pytest

from planning.case import JOURNAL, Case
from planning.phantom import make_phantom
from tests.navigation.station.browser import artifacts_dir, driver, require_browser

WAIT = 90.0  # generous: two shared cores, SwiftShader
READ = """
const t = (id) => { const e = document.getElementById(id); return e ? e.textContent : null; };
const steps = {};
for (const li of document.querySelectorAll('#proc-steps li')) steps[li.dataset.step] = li.textContent;
const ids = ['proc-waiting', 'proc-refused', 'proc-error', 'rec-live', 'pivot-poses', 'pivot-rms',
  'pivot-spread', 'pivot-attempt', 'pivot-result-digitizer', 'pivot-result-tool', 'plm-window', 'plm-jitter',
  'plm-result-PLM1', 'plm-result-PLM2', 'plm-result-PLM3', 'reg-fre', 'reg-tre-entry',
  'plan-summary', 'nav-ready', 'step'];
const out = {steps, hidden: document.getElementById('procedure').hidden};
for (const id of ids) out[id] = t(id);
return out;
"""


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory) -> Path:
    return artifacts_dir(tmp_path_factory, "station-screenshots")


@pytest.fixture
def walk(tmp_path):
    paths = require_browser()
    from dentnav.cli import navigate

    d = tmp_path / "case"
    Case.create(d, plan=make_phantom().plan)
    ns = argparse.Namespace(
        source=["sim"], case=str(d), mode="freehand", host="127.0.0.1", port=0, token=None,
        duration=None, rate=48.0, stray=0, seed=0, json=False, procedure=True, quick=True,
    )  # fmt: skip
    srv = navigate.build(ns)
    host, port = srv.start()
    drv = driver(paths, window="1400,1400", wait=WAIT)
    try:
        drv.get(f"http://{host}:{port}/")
        yield drv, srv, d
    finally:
        drv.quit()
        srv.close()


def _shown(text: str, value: float) -> bool:
    """A figure the page shows with 3 decimals of the message's 4 (rounded twice)."""
    return abs(float(text) - value) <= 0.0005 + 0.00005 + 1e-9


def _read(drv) -> dict:
    return drv.execute_script(READ)


def _wait(drv, cond, what: str) -> dict:
    t_end, last = time.monotonic() + WAIT, None
    while time.monotonic() < t_end:
        last = _read(drv)
        if not last["hidden"] and cond(last):
            return last
        time.sleep(0.15)
    raise AssertionError(f"timed out waiting for {what}; page shows {last}")


def _click(drv, element_id: str) -> None:
    drv.execute_script(f"document.getElementById('{element_id}').click();")


def _done(step: str):
    return lambda s: s["steps"][step].split(": ")[1].startswith("done")


def _live(step: str, kind: str, attempt: int, poses: int):
    """The page shows at least ``poses`` of attempt ``attempt`` of a ``kind`` capture of
    ``step`` (in progress: the live figures are that step's)."""
    return lambda s: ("in progress" in s["steps"][step] and s["pivot-attempt"] == f"{attempt} ({kind})"
                      and int(s["pivot-poses"]) >= poses)  # fmt: skip


def _pivot(drv, role: str, step: str) -> dict:
    """Pivot until the step is done (a refused attempt is pivoted again)."""
    for attempt in (1, 2, 3):
        _click(drv, f"btn-pivot-{role}")
        s = _wait(drv, _live(step, "pivot", attempt, 40), f"{role} pivot poses")
        assert s["pivot-rms"] != "—" and 0.0 < float(s["pivot-rms"]) < 2.0, s
        assert 15.0 < float(s["pivot-spread"]) < 60.0, s
        _click(drv, "btn-pivot-finish")
        s = _wait(drv, lambda s: "refused" in s["proc-refused"] or _done(step)(s)
                  or "StartSpin" in s["proc-waiting"], f"{role} pivot result")  # fmt: skip
        if "refused" not in s["proc-refused"]:
            return s
    raise AssertionError(f"{role} pivot refused 3 times: {s}")


def test_the_procedure_walked_from_the_page(walk, artifacts) -> None:
    drv, srv, d = walk
    s = _wait(drv, lambda s: s["steps"], "the procedure panel")
    assert "site 36" in s["plan-summary"] and "Ø 4.1 × 10.0 mm" in s["plan-summary"]
    _click(drv, "btn-install")
    _wait(drv, _done("install_patient_marker"), "step 1")
    drv.execute_script(
        "document.getElementById('pt-id').value = 'PID-4711';"
        "document.getElementById('pt-birth').value = '1970-05-04';"
    )
    _click(drv, "btn-patient")
    _wait(drv, _done("patient_information"), "step 2")
    for role, step in (("patient", "recognise_patient_marker"),
                       ("digitizer", "recognise_digitizer_marker"),
                       ("tool", "recognise_handpiece_marker")):  # fmt: skip
        _click(drv, f"btn-rec-{role}")
        s = _wait(drv, _done(step), step)
        assert s["rec-live"] == f"{Case.open(d).result(step)['marker']} recognised", s
    _pivot(drv, "digitizer", "calibrate_digitizer_tip")
    s = _wait(drv, _done("calibrate_digitizer_tip"), "step 6")
    saved = Case.open(d).result("calibrate_digitizer_tip")
    rms, verdict = s["pivot-result-digitizer"].removeprefix("RMS ").split(" mm, ")[:2]
    assert _shown(rms, saved["rms_mm"]) and verdict.startswith(saved["verdict"]), (s, saved)
    _pivot(drv, "tool", "calibrate_handpiece_tip")
    _click(drv, "btn-spin-start")
    _wait(drv, _live("calibrate_handpiece_tip", "spin", 2, 20), "spin")
    _click(drv, "btn-spin-finish")
    _wait(drv, _done("calibrate_handpiece_tip"), "step 7")
    for i, name in enumerate(("PLM1", "PLM2", "PLM3"), start=1):
        time.sleep(0.5)  # the hand settles on the bead (0.15 s) before the pedal
        _click(drv, f"btn-plm-{name}")
        s = _wait(drv, _done(f"digitize_plm{i}"), f"digitize {name}")
        saved = Case.open(d).result(f"digitize_plm{i}")
        assert _shown(s[f"plm-result-{name}"], saved["jitter_rms_mm"]), (s, saved)
        assert _shown(s["plm-jitter"], saved["jitter_rms_mm"]), (s, saved)
    _click(drv, "btn-register")
    s = _wait(drv, lambda s: s["reg-fre"] != "—", "the registration")
    case = Case.open(d)
    reg = case.result("registration")
    assert _shown(s["reg-fre"], reg["fre_mm"]), (s["reg-fre"], reg)
    assert _shown(s["reg-tre-entry"], reg["tre_entry_mm"]), (s["reg-tre-entry"], reg)
    assert 0.0 < reg["fre_mm"] < 1.0 and s["proc-error"] == ""
    assert case.next_step is None and s["nav-ready"].startswith("navigation: ready")
    assert case.patient.patient_id == "PID-4711" and case.patient.birth_date == "1970-05-04"
    assert case.patient.name == ""  # not filled in: not sent
    assert (d / "case.json").is_file() and len(list((d / JOURNAL).iterdir())) >= 11
    drv.save_screenshot(str(artifacts / "station-procedure.png"))
    # the freehand navigation takes over once the procedure is complete
    s = _wait(drv, lambda s: "navigation (simulated freehand)" in s["step"], "navigation")
    assert s["step"].startswith("case: procedure complete · ")
    assert srv.error is None and srv.state.navigator is None  # eq. 1 of the case now
    assert np.allclose(srv.state.guide.chain.T_ct_patient, case.T_ct_patient())
