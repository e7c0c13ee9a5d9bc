"""DisplayState: validation naming the field, guidance consistency, derived figures."""

import numpy as np
import pytest

from navigation.display.scene import DisplayState
from navigation.guidance.guide import Guidance, GuidanceStatus, figures
from planning import se3
from planning.errors import InputError, PlanError, TransformError

from .conftest import MM, tip_in_ct


def test_figures_from_the_tip_pose(phantom):
    T = tip_in_ct(phantom, 0.3 * MM, -0.4 * MM, 4 * MM, tilt=np.radians(3))
    st = DisplayState(phantom.plan, T_ct_tip=T)
    f = st.figures
    assert f.lateral == pytest.approx(0.5 * MM)
    assert f.depth == pytest.approx(4 * MM)
    assert f.angle == pytest.approx(np.radians(3))
    assert f.remaining == pytest.approx(phantom.plan.implant().drill_depth - 4 * MM)
    assert st.tracking_ok and st.lost_reason is None
    np.testing.assert_allclose(st.T_path_tip[:3, 3], [0.3 * MM, -0.4 * MM, 4 * MM], atol=1e-12)


def test_from_guidance_uses_the_chain_pose_and_status(phantom):
    imp = phantom.plan.implant()
    T_path_tip = se3.make_transform(None, (0.2 * MM, 0.1 * MM, 2 * MM))
    g = Guidance(GuidanceStatus.OK, figures(T_path_tip, imp.drill_depth), T_path_tip, 0.01)
    st = DisplayState.from_guidance(phantom.plan, g, timestamp=2.0)
    np.testing.assert_allclose(st.T_ct_tip, imp.T_ct_path @ T_path_tip, atol=1e-12)
    assert st.tracking_ok
    stale = DisplayState.from_guidance(phantom.plan, g._replace(status=GuidanceStatus.STALE))
    assert stale.stale and not stale.tracking_ok and stale.lost_reason == "stale poses"
    gone = Guidance(GuidanceStatus.MISSING_TOOL, None, None, None)
    st = DisplayState.from_guidance(phantom.plan, gone)
    assert st.T_ct_tip is None and st.figures is None
    assert st.lost_reason == "handpiece not seen"


def test_stale_flag_and_missing_pose(phantom):
    T = tip_in_ct(phantom, 0, 0, 0)
    assert DisplayState(phantom.plan, T_ct_tip=T, stale=True).lost_reason == "stale poses"
    assert DisplayState(phantom.plan).lost_reason == "no handpiece pose"


def test_nan_pose_names_the_field(phantom):
    T = tip_in_ct(phantom, 0, 0, 0)
    T[0, 3] = np.nan
    with pytest.raises(TransformError, match="T_ct_tip"):
        DisplayState(phantom.plan, T_ct_tip=T)
    with pytest.raises(TransformError, match="T_ct_dtip"):
        DisplayState(phantom.plan, T_ct_dtip=np.eye(3))


def test_unknown_implant_names_the_site(phantom):
    with pytest.raises(PlanError, match="site: got 46"):
        DisplayState(phantom.plan, site=46)
    with pytest.raises(PlanError, match="site"):
        DisplayState(phantom.plan, site=99)


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"timestamp": float("inf")}, "timestamp"),
        ({"stale": "yes"}, "stale"),
        ({"drill_diameter": 4.1}, "drill_diameter"),  # millimetres given as metres
        ({"label": "x" * 200}, "label"),
        ({"volume": np.zeros((3, 3, 3))}, "volume"),
        ({"guidance": (1, 2)}, "guidance"),
    ],
)
def test_bad_fields(phantom, kw, field):
    with pytest.raises(InputError, match=field):
        DisplayState(phantom.plan, **kw)


def test_plan_must_be_a_plan():
    with pytest.raises(InputError, match="plan"):
        DisplayState({"implants": []})


def test_guidance_and_pose_must_agree(phantom):
    imp = phantom.plan.implant()
    T_path_tip = se3.make_transform(None, (0.0, 0.0, 2 * MM))
    g = Guidance(GuidanceStatus.OK, figures(T_path_tip, imp.drill_depth), T_path_tip, 0.0)
    wrong = imp.T_ct_path @ se3.make_transform(None, (0.0, 0.0, 3 * MM))
    with pytest.raises(InputError, match="T_ct_tip"):
        DisplayState(phantom.plan, T_ct_tip=wrong, guidance=g)
    ok = DisplayState(phantom.plan, T_ct_tip=imp.T_ct_path @ T_path_tip, guidance=g)
    assert ok.figures is g.figures
