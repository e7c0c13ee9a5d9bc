import copy
import json
import os
import stat

import numpy as np
import pytest

from planning.errors import (
    FileAccessError,
    FileFormatError,
    GeometryError,
    PlanError,
    UnitsError,
)
from planning.plan import CTReference, Implant, ImplantPlan, load_plan, save_plan
from planning.safety import Margins, NerveCanal, Obstacle, SafetyStructures

MM = 1e-3


def plan_doc():
    """A plan file as a dict (mm)."""
    return {
        "schema_version": 1,
        "kind": "dentnav.implant_plan",
        "units": "mm",
        "ct": {"series_uid": "1.2.3", "path": "ct"},
        "implants": [
            {
                "site": 36,
                "entry_mm": [40.0, -15.0, -51.5],
                "apex_mm": [40.0, -15.0, -61.5],
                "diameter_mm": 4.1,
                "length_mm": 10.0,
                "drill_depth_mm": 10.5,
            },
        ],
        "fiducials_mm": {"PLM1": [34, -37, -48], "PLM2": [46, -23, -48], "PLM3": [34, 7, -48]},
        "safety": {
            "margins_mm": {"nerve": 2.0},
            "nerves": [
                {
                    "name": "IAN",
                    "radius_mm": 1.3,
                    "points_mm": [[39, -43, -68], [39, -15, -67.5], [39, 13, -68]],
                }
            ],
            "obstacles": [
                {
                    "name": "35",
                    "kind": "root",
                    "start_mm": [40, -23.5, -50.5],
                    "end_mm": [40, -23.5, -64],
                    "radius_mm": 2.3,
                }
            ],
        },
    }


def write(tmp_path, doc):
    p = tmp_path / "plan.json"
    p.write_text(json.dumps(doc))
    return p


def load_doc(tmp_path, doc):
    return ImplantPlan.load(write(tmp_path, doc))


def test_round_trip_file(tmp_path):
    plan = load_doc(tmp_path, plan_doc())
    out = save_plan(plan, tmp_path / "again.json")
    back = load_plan(out)
    assert back.to_dict() == plan.to_dict()
    imp = back.implant(36)
    np.testing.assert_allclose(imp.entry, [0.040, -0.015, -0.0515])
    assert imp.length == pytest.approx(10 * MM) and imp.diameter == pytest.approx(4.1 * MM)
    assert imp.drill_depth == pytest.approx(10.5 * MM)
    np.testing.assert_allclose(back.fiducial_points()[1], [0.046, -0.023, -0.048])
    assert back.fiducial_names == ("PLM1", "PLM2", "PLM3")
    assert back.ct == CTReference("1.2.3", "ct")
    assert back.safety.margins == Margins()
    assert [f.name for f in tmp_path.iterdir() if f.name.startswith(".")] == []


def test_round_trip_in_memory_random_plans():
    rng = np.random.default_rng(11)
    for _ in range(20):
        entry = rng.uniform(-0.08, 0.08, 3)
        axis = rng.normal(size=3)
        imp = Implant.from_axis(
            int(rng.choice([14, 25, 36, 46])),
            entry,
            axis,
            rng.uniform(6, 16) * MM,
            rng.uniform(3, 6) * MM,
        )
        plan = ImplantPlan((imp,), {f"PLM{i + 1}": rng.uniform(-0.05, 0.05, 3) for i in range(4)})
        back = ImplantPlan.from_dict(json.loads(json.dumps(plan.to_dict())))
        b = back.implants[0]
        np.testing.assert_allclose(b.entry, imp.entry, atol=1e-9)
        np.testing.assert_allclose(b.apex, imp.apex, atol=1e-9)
        assert b.diameter == pytest.approx(imp.diameter, abs=1e-9)
        np.testing.assert_allclose(back.T_ct_path(), plan.T_ct_path(), atol=1e-6)


def test_axis_form_equals_apex_form(tmp_path):
    doc = plan_doc()
    imp = doc["implants"][0]
    del imp["apex_mm"]
    imp["axis"] = [0, 0, -3]
    plan = load_doc(tmp_path, doc)
    np.testing.assert_allclose(plan.implants[0].apex, [0.040, -0.015, -0.0615])
    np.testing.assert_allclose(plan.implants[0].drill_end, [0.040, -0.015, -0.062])


@pytest.mark.parametrize(
    ("mutate", "error", "pattern"),
    [
        (
            lambda d: d["implants"][0].update(diameter_mm=50),
            PlanError,
            r"implants\[0\]\.diameter_mm: got 50, expected 2\.5–7 mm \(in .*plan\.json\)",
        ),
        (
            lambda d: d["implants"][0].update(diameter_mm=-4),
            PlanError,
            r"implants\[0\]\.diameter_mm: got -4, expected 2\.5–7 mm",
        ),
        (
            lambda d: (
                d["implants"][0].update(apex_mm=[40.0, -15.0, -51.5], length_mm=None)
                or d["implants"][0].pop("length_mm")
            ),
            PlanError,
            r"implants\[0\]\.apex_mm: got .*expected a point distinct from entry_mm",
        ),
        (
            lambda d: d["implants"][0].update(site=19),
            PlanError,
            r"implants\[0\]\.site: got 19, expected a permanent-tooth FDI code",
        ),
        (lambda d: d["implants"][0].update(site=75), PlanError, r"implants\[0\]\.site: got 75"),
        (
            lambda d: d["implants"][0].update(diameter_mm=0.0041),
            UnitsError,
            r"implants\[0\]\.diameter_mm: got 0\.0041.*looks like metres",
        ),
        (
            lambda d: d["implants"][0].update(
                entry_mm=[0.040, -0.015, -0.0515], apex_mm=[0.040, -0.015, -0.0615], length_mm=0.01
            ),
            UnitsError,
            r"implants\[0\]\.length_mm: got 0\.01.*looks like metres",
        ),
        (
            lambda d: d["implants"][0].update(length_mm=12),
            PlanError,
            r"implants\[0\]\.length_mm: got 12, expected \|apex_mm − entry_mm\| = 10\.000",
        ),
        (
            lambda d: d["implants"][0].update(drill_depth_mm=14),
            PlanError,
            r"implants\[0\]\.drill_depth_mm: got 14, expected 1–13 mm",
        ),
        (
            lambda d: d["implants"][0].update(diamter_mm=4),
            FileFormatError,
            r"implants\[0\]\.diamter_mm: got unknown field",
        ),
        (
            lambda d: d["implants"][0].pop("diameter_mm"),
            FileFormatError,
            r"implants\[0\]\.diameter_mm: got missing",
        ),
        (
            lambda d: d["implants"][0].update(axis=[0, 0, 1]),
            FileFormatError,
            r"apex_mm/axis: got both, expected exactly one",
        ),
        (
            lambda d: d["implants"][0].update(entry_mm=[1, 2]),
            PlanError,
            r"implants\[0\]\.entry_mm: got \[1, 2\], expected a list of 3 numbers in mm",
        ),
        (
            lambda d: d["implants"][0].update(diameter_mm="4.1"),
            PlanError,
            r"implants\[0\]\.diameter_mm: got '4\.1', expected a finite number in mm",
        ),
        (
            lambda d: d.update(schema_version=2),
            FileFormatError,
            r"schema_version: got 2, expected ≤ 1 \(.*newer dentnav",
        ),
        (lambda d: d.pop("schema_version"), FileFormatError, r"schema_version: got missing"),
        (lambda d: d.update(kind="other"), FileFormatError, r"kind: got other"),
        (lambda d: d.update(units="m"), UnitsError, r"units: got m, expected 'mm'"),
        (lambda d: d.update(implants=[]), PlanError, r"implants: got \[\], expected a non-empty"),
        (
            lambda d: d["implants"].append(copy.deepcopy(d["implants"][0])),
            PlanError,
            r"implants: got site 36 planned twice",
        ),
        (
            lambda d: d.update(
                fiducials_mm={"PLM1": [0, 0, 0], "PLM3": [1, 0, 0], "PLM4": [0, 1, 0]}
            ),
            PlanError,
            r"fiducials_mm: got \['PLM1', 'PLM3', 'PLM4'\], expected names PLM1\.\.PLMn",
        ),
        (
            lambda d: d.update(
                fiducials_mm={"PLM1": [0, 0, 0], "PLM2": [10, 0, 0], "PLM3": [20, 0, 0]}
            ),
            GeometryError,
            r"fiducials_mm: got second singular value .*non-collinear",
        ),
        (
            lambda d: d.update(
                fiducials_mm={
                    "PLM1": [0.034, -0.037, -0.048],
                    "PLM2": [0.046, -0.023, -0.048],
                    "PLM3": [0.034, 0.007, -0.048],
                }
            ),
            UnitsError,
            r"fiducials_mm: got spread .*look like metres",
        ),
        (
            lambda d: d["safety"]["nerves"][0].update(radius_mm=13),
            PlanError,
            r"safety\.nerves\[0\]\.radius_mm: got 13, expected 0\.3–5 mm",
        ),
        (
            lambda d: d["safety"]["obstacles"][0].update(kind="crown"),
            PlanError,
            r"safety\.obstacles\[0\]\.kind: got crown",
        ),
    ],
)
def test_bad_plan_files(tmp_path, mutate, error, pattern):
    doc = plan_doc()
    mutate(doc)
    with pytest.raises(error, match=pattern):
        load_doc(tmp_path, doc)


def test_unreadable_files(tmp_path):
    with pytest.raises(FileAccessError, match="cannot read plan"):
        ImplantPlan.load(tmp_path / "none.json")
    p = tmp_path / "bad.json"
    p.write_text('{"schema_version": 1,')
    with pytest.raises(FileFormatError, match=r"bad\.json: not valid JSON .*line 1"):
        ImplantPlan.load(p)
    p.write_text("[1, 2]")
    with pytest.raises(FileFormatError, match=r"document: got list, expected a JSON object"):
        ImplantPlan.load(p)


def test_code_side_validation():
    with pytest.raises(
        UnitsError, match=r"implant 36\.diameter: got 4\.1 m.*looks like millimetres"
    ):
        Implant(36, [0, 0, 0], [0, 0, -0.01], 4.1)
    with pytest.raises(UnitsError, match=r"implant 36\.entry: .*looks like millimetres"):
        Implant(36, [40, -15, -51], [40, -15, -61], 4.1 * MM)
    with pytest.raises(PlanError, match=r"implant 36\.apex: got .*distinct from the entry"):
        Implant(36, [0, 0, 0], [0, 0, 0], 4 * MM)
    with pytest.raises(
        PlanError,
        match=r"implant 36 length \|apex − entry\|: got 0\.05 m, "
        r"expected 4–20 mm",
    ):
        Implant(36, [0, 0, 0], [0, 0, -0.05], 4 * MM)
    with pytest.raises(PlanError, match=r"implant\.site: got 99"):
        Implant(99, [0, 0, 0], [0, 0, -0.01], 4 * MM)
    with pytest.raises(PlanError, match=r"implant\.axis: got .*non-zero direction"):
        Implant.from_axis(36, [0, 0, 0], [0, 0, 0], 0.01, 4 * MM)
    with pytest.raises(
        PlanError, match=r"implant 36\.drill_depth: got 0\.0135 m, expected 1–13 mm"
    ):
        Implant(36, [0, 0, 0], [0, 0, -0.01], 4 * MM, drill_depth=0.0135)
    imp = Implant(36, [0, 0, 0], [0, 0, -0.01], 4 * MM)
    with pytest.raises(PlanError, match=r"implants: got 0, expected one or more"):
        ImplantPlan((), {})
    with pytest.raises(PlanError, match=r"fiducials: got \['PLM1', 'PLM2'\]"):
        ImplantPlan((imp,), {"PLM1": [0, 0, 0], "PLM2": [0.01, 0, 0]})
    fids = {"PLM1": [0, 0, 0], "PLM2": [0.0005, 0, 0], "PLM3": [0, 0.02, 0]}
    with pytest.raises(GeometryError, match=r"at least 1 mm apart"):
        ImplantPlan((imp,), fids)
    plan = ImplantPlan((imp,), {"PLM1": [0, 0, 0], "PLM2": [0.02, 0, 0], "PLM3": [0, 0.02, 0]})
    with pytest.raises(PlanError, match=r"site: got 37, expected one of the planned sites 36"):
        plan.implant(37)


def test_save_is_atomic_with_mode(tmp_path):
    plan = load_doc(tmp_path, plan_doc())
    p = plan.save(tmp_path / "private.json", mode=0o600)
    assert stat.S_IMODE(os.stat(p).st_mode) == 0o600
    doc = json.loads(p.read_text())
    assert doc["schema_version"] == 1 and doc["units"] == "mm"


def test_plan_check_uses_structures():
    imp = Implant(36, [0, 0, 0], [0, 0, -0.01], 4 * MM)
    nerve = NerveCanal("IAN", [[-0.02, 0, -0.016], [0.02, 0, -0.016]], 1 * MM)
    root = Obstacle("35", "root", [0.007, 0, 0], [0.007, 0, -0.012], 2 * MM)
    fids = {"PLM1": [0, 0, 0.01], "PLM2": [0.02, 0, 0.01], "PLM3": [0, 0.02, 0.01]}
    plan = ImplantPlan((imp,), fids, SafetyStructures((nerve,), (root,)))
    report = plan.check()
    d = {c.structure: c.distance for c in report.clearances}
    assert d["IAN"] == pytest.approx(6 * MM - 2 * MM - 1 * MM)
    assert d["35"] == pytest.approx(7 * MM - 4 * MM)


def test_more_file_errors(tmp_path):
    doc = plan_doc()
    imp = doc["implants"][0]
    del imp["apex_mm"]
    imp["axis"] = [0, 0, 0]
    with pytest.raises(
        PlanError, match=r"implants\[0\]\.axis: got \[0, 0, 0\], expected a non-zero"
    ):
        load_doc(tmp_path, doc)
    del imp["length_mm"]
    imp["axis"] = [0, 0, -1]
    with pytest.raises(
        FileFormatError,
        match=r"implants\[0\]\.length_mm: got missing, expected a "
        r"length when the axis is given",
    ):
        load_doc(tmp_path, doc)
    doc = plan_doc()
    doc["schema_version"] = "1"
    with pytest.raises(FileFormatError, match=r"schema_version: got '1', expected 1"):
        load_doc(tmp_path, doc)
    p = tmp_path / "latin.json"
    p.write_bytes(b'{"description": "\xe9"}')
    with pytest.raises(FileFormatError, match=r"latin\.json: not UTF-8 text"):
        ImplantPlan.load(p)
    doc = plan_doc()
    doc["implants"][0]["entry_mm"] = [40.0, float("nan"), -51.5]
    with pytest.raises(PlanError, match=r"entry_mm: got .*expected 3 finite numbers in mm"):
        load_doc(tmp_path, doc)
    doc = plan_doc()
    doc["safety"]["nerves"] = {"a": 1}
    with pytest.raises(PlanError, match=r"safety\.nerves: got dict, expected a list"):
        load_doc(tmp_path, doc)
    doc = plan_doc()
    doc["safety"]["nerves"][0]["points_mm"] = "a line"
    with pytest.raises(PlanError, match=r"points_mm: got a line, expected a list of at least 2"):
        load_doc(tmp_path, doc)


def test_plan_without_safety_section_or_nerve_is_not_safe(tmp_path):
    doc = plan_doc()
    del doc["safety"]
    report = load_doc(tmp_path, doc).check()
    assert report.verdict == "incomplete" and not report.safe
    assert "no safety structures" in report.unchecked[0]
    doc = plan_doc()
    doc["safety"]["nerves"] = []
    report = load_doc(tmp_path, doc).check()
    assert report.verdict == "incomplete" and "no nerve canal" in report.unchecked[0]
    assert load_doc(tmp_path, plan_doc()).check().safe


def test_plan_check_against_its_ct(tmp_path):
    from planning.ct import CTVolume

    plan = load_doc(tmp_path, plan_doc())
    ct = CTVolume.from_array(np.zeros((30, 60, 40)), (1 * MM,) * 3, (20 * MM, -45 * MM, -75 * MM))
    assert plan.check(ct).safe
    doc = plan_doc()
    for key in ("entry_mm", "apex_mm"):
        doc["implants"][0][key][0] += 360.0
    report = load_doc(tmp_path, doc).check(ct)
    assert report.verdict == "unsafe" and not report.violations
    assert "lie outside the CT volume" in report.placement[0]
