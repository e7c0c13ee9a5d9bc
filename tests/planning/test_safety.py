import logging

import numpy as np
import pytest

from planning.errors import GeometryError, InputError, UnitsError, UnsafePlanError
from planning.plan import Implant, ImplantPlan
from planning.safety import (
    Margins,
    NerveCanal,
    Obstacle,
    SafetyStructures,
    check,
    require_safe,
)

MM = 1e-3
FIDS = {"PLM1": [0.03, 0, 0.01], "PLM2": [-0.03, 0, 0.01], "PLM3": [0, 0.03, 0.01]}


def vertical(site=36, x=0.0, y=0.0, length=10 * MM, diameter=4 * MM, depth=None):
    """An implant with its entry at (x, y, 0) and its axis along −z."""
    return Implant(site, [x, y, 0.0], [x, y, -length], diameter, depth)


def plan_with(implants, nerves=(), obstacles=(), margins=None):
    return ImplantPlan(
        tuple(implants),
        FIDS,
        SafetyStructures(tuple(nerves), tuple(obstacles), margins or Margins()),
    )


def by_structure(report):
    return {c.structure: c for c in report.clearances}


# --- geometry --------------------------------------------------------------------------------


def test_root_parallel_clearance():
    root = Obstacle("35", "root", [6 * MM, 0, 0], [6 * MM, 0, -12 * MM], 2 * MM)
    c = by_structure(check(plan_with([vertical()], obstacles=[root])))["35"]
    # 6 mm between axes − 2 mm implant radius − 2 mm root radius
    assert c.distance == pytest.approx(2 * MM)
    assert c.margin == pytest.approx(1.5 * MM) and c.ok and c.kind == "root"


def test_nerve_below_apex_unsafe():
    nerve = NerveCanal("IAN", [[-20 * MM, 0, -15 * MM], [20 * MM, 0, -15 * MM]], 1.5 * MM)
    report = check(plan_with([vertical()], nerves=[nerve]))
    c = report.clearances[0]
    # 15 − 10 mm along the axis − 2 mm − 1.5 mm = 1.5 mm < 2 mm
    assert c.distance == pytest.approx(1.5 * MM)
    assert c.depth == pytest.approx(10 * MM)
    np.testing.assert_allclose(c.point_implant, [0, 0, -10 * MM], atol=1e-12)
    np.testing.assert_allclose(c.point_structure, [0, 0, -15 * MM], atol=1e-12)
    assert not c.ok and not report.safe and report.violations == (c,)


def test_drill_deeper_than_implant_counts_and_overlap_is_negative():
    nerve = NerveCanal("IAN", [[-20 * MM, 0, -15 * MM], [20 * MM, 0, -15 * MM]], 1.5 * MM)
    imp = vertical(length=10 * MM, depth=12 * MM)
    c = check(plan_with([imp], nerves=[nerve])).clearances[0]
    assert c.distance == pytest.approx(-0.5 * MM)  # 3 − 2 − 1.5
    assert c.depth == pytest.approx(12 * MM)


def test_skew_nerve_beside_axis():
    nerve = NerveCanal("IAN", [[3 * MM, -10 * MM, -5 * MM], [3 * MM, 10 * MM, -5 * MM]], 0.5 * MM)
    c = check(plan_with([vertical(diameter=3 * MM)], nerves=[nerve])).clearances[0]
    assert c.distance == pytest.approx(3 * MM - 1.5 * MM - 0.5 * MM)
    assert c.depth == pytest.approx(5 * MM)


def test_point_obstacle_and_existing_implant_margin():
    pt = Obstacle("old", "implant", [5 * MM, 0, -20 * MM])
    assert pt.is_point
    c = check(plan_with([vertical()], obstacles=[pt])).clearances[0]
    assert c.distance == pytest.approx(np.hypot(5, 10) * MM - 2 * MM)
    assert c.margin == pytest.approx(3 * MM) and c.kind == "implant"


def test_two_planned_implants_too_close():
    a = vertical(36, 0, 0, diameter=4.1 * MM)
    b = vertical(37, 0, 7 * MM, diameter=4.8 * MM)
    report = check(plan_with([a, b]))
    (c,) = report.clearances
    assert c.implant == "36" and c.structure == "planned 37"
    assert c.distance == pytest.approx(7 * MM - 2.05 * MM - 2.4 * MM)
    assert not report.safe


def test_custom_margins_change_the_verdict():
    root = Obstacle("35", "root", [6 * MM, 0, 0], [6 * MM, 0, -12 * MM], 2 * MM)
    plan = plan_with([vertical(16)], obstacles=[root])
    assert check(plan).safe and check(plan).verdict == "safe"
    assert not check(plan, Margins(root=2.5 * MM)).safe
    assert check(plan, Margins(root=2.5 * MM)).verdict == "unsafe"


def test_no_nerve_for_posterior_mandible_is_incomplete_not_safe():
    root = Obstacle("35", "root", [9 * MM, 0, 0], [9 * MM, 0, -12 * MM], 2 * MM)
    report = check(plan_with([vertical(36)], obstacles=[root]))
    assert not report.violations and not report.safe and not report.complete
    assert report.verdict == "incomplete"
    assert report.unchecked == (
        "implant 36: mandibular posterior site but the plan has no nerve canal; "
        "nerve clearance not checked",
    )
    assert report.describe().startswith("plan safety INCOMPLETE (not checked): implant 36")
    assert report.to_dict()["safe"] is False and report.to_dict()["verdict"] == "incomplete"
    assert check(plan_with([vertical(11)], obstacles=[root])).safe


def test_no_safety_structures_is_incomplete_not_safe():
    report = check(plan_with([vertical(11)]))
    assert report.verdict == "incomplete" and not report.safe
    assert "no safety structures" in report.unchecked[0]
    assert "no clearance checked" in report.unchecked[0]
    with pytest.raises(
        UnsafePlanError,
        match=r"plan safety: got incomplete, expected every clearance checked "
        r"\(the plan has no safety structures.*explicit override\)",
    ):
        require_safe(plan_with([vertical(11)]))
    assert require_safe(plan_with([vertical(11)]), override=True).overridden


def test_implant_far_from_the_fiducials_or_outside_the_ct():
    from planning.ct import CTVolume
    from planning.errors import PlanError

    root = Obstacle("12", "root", [-12 * MM, 0, 0], [-12 * MM, 0, -12 * MM], 2 * MM)
    far = plan_with([vertical(11, x=360 * MM)], obstacles=[root])
    report = check(far)
    assert report.verdict == "unsafe" and not report.violations
    assert "entry 3" in report.placement[0] and "nearest fiducial" in report.placement[0]
    with pytest.raises(
        PlanError,
        match=r"implant placement: expected every implant inside the CT and near the fiducials "
        r"\(implant 11: entry",
    ):
        require_safe(far, override=True)  # no override for an implant out of place
    ct = CTVolume.from_array(np.zeros((20, 20, 20)), (1 * MM,) * 3, (-9 * MM,) * 3)
    near = plan_with([vertical(11, x=5 * MM)], obstacles=[root])
    assert check(near).safe
    inside = plan_with([vertical(11, length=8 * MM)], obstacles=[root])
    assert check(inside, ct=ct).safe
    deep = check(near, ct=ct)  # drill end 10 mm deep: below the CT (9 mm)
    assert deep.verdict == "unsafe"
    assert (
        "implant 11: drill end (5.0, 0.0, -10.0) mm lies outside the CT volume"
        in (deep.placement[0])
    )


def test_report_to_dict_in_mm():
    nerve = NerveCanal("IAN", [[-20 * MM, 0, -15 * MM], [20 * MM, 0, -15 * MM]], 1.5 * MM)
    d = check(plan_with([vertical()], nerves=[nerve])).to_dict()
    assert d["safe"] is False and d["violations"] == 1
    assert d["clearances"][0]["distance_mm"] == pytest.approx(1.5)
    assert d["min_clearance_mm"] == pytest.approx(1.5)
    assert d["margins_mm"] == {"nerve": 2.0, "root": 1.5, "implant": 3.0}


# --- refusing unsafe plans -----------------------------------------------------------------


def test_require_safe_refuses_and_override(caplog):
    nerve = NerveCanal("IAN", [[-20 * MM, 0, -15 * MM], [20 * MM, 0, -15 * MM]], 1.5 * MM)
    plan = plan_with([vertical()], nerves=[nerve])
    with pytest.raises(
        UnsafePlanError,
        match=r"implant 36 ↔ nerve 'IAN' clearance: got 1\.50 mm, "
        r"expected ≥ 2\.00 mm.*explicit override",
    ):
        require_safe(plan)
    with caplog.at_level(logging.WARNING, logger="planning.safety"):
        report = require_safe(plan, override=True)
    assert report.overridden and not report.safe
    assert "override" in caplog.text


def test_require_safe_passes_safe_plan():
    root = Obstacle("12", "root", [9 * MM, 0, 0], [9 * MM, 0, -12 * MM], 2 * MM)
    report = require_safe(plan_with([vertical(11)], obstacles=[root]))
    assert report.safe and not report.overridden


# --- structure validation --------------------------------------------------------------------


def test_structure_validation():
    with pytest.raises(GeometryError, match=r"nerve 'n'\.points"):
        NerveCanal("n", [[0, 0, 0]], 1 * MM)
    with pytest.raises(UnitsError, match=r"radius.*looks like millimetres"):
        NerveCanal("n", [[0, 0, 0], [0.01, 0, 0]], 1.2)
    with pytest.raises(InputError, match=r"radius: got 0.01 m, expected 0.3–5 mm"):
        NerveCanal("n", [[0, 0, 0], [0.01, 0, 0]], 0.01)
    with pytest.raises(InputError, match=r"kind: got tooth, expected 'root' or 'implant'"):
        Obstacle("x", "tooth", [0, 0, 0])
    with pytest.raises(InputError, match=r"CT coordinates in metres"):
        Obstacle("x", "root", [40, 0, 0])
    with pytest.raises(UnitsError, match=r"margins\.nerve"):
        Margins(nerve=2.0)


def test_structures_dict_round_trip():
    s = SafetyStructures(
        (NerveCanal("IAN", [[0, 0, -0.015], [0.01, 0, -0.016], [0.02, 0, -0.015]], 1.3 * MM),),
        (
            Obstacle("35", "root", [0.006, 0, 0], [0.006, 0, -0.012], 2 * MM),
            Obstacle("p", "implant", [0.01, 0.01, 0]),
        ),
        Margins(nerve=2.5 * MM),
    )
    back = SafetyStructures.from_dict(s.to_dict())
    assert back.margins == s.margins
    np.testing.assert_allclose(back.nerves[0].points, s.nerves[0].points, atol=1e-12)
    assert back.obstacles[1].is_point and back.obstacles[0].radius == pytest.approx(2 * MM)


def test_nerve_in_millimetres_refused():
    with pytest.raises(InputError, match=r"nerve 'n'\.points: got .*CT coordinates in metres"):
        NerveCanal("n", [[40, -15, -60], [40, 5, -61]], 1.2 * MM)
