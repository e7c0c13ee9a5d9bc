"""Guidance figures and status: exact values for known offsets, zero on the path, freshness."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from navigation.guidance.chain import TransformChain
from navigation.guidance.guide import GuidanceStatus, Guide, figures, guide_from_mm
from navigation.markers.pose import MarkerPose, MarkerStatus
from planning import se3
from planning.errors import InputError, TransformError

D = 0.010  # planned depth [m]


def tip_pose(x, y, z, tilt=0.0, azimuth=0.0):
    """Tip at (x, y, z) in path, drill axis tilted by ``tilt`` toward ``azimuth`` [rad]."""
    axis = [math.sin(tilt) * math.cos(azimuth), math.sin(tilt) * math.sin(azimuth), math.cos(tilt)]
    return se3.frame_from_z(axis, [x, y, z])


@pytest.mark.parametrize("depth", [0.0, 0.004, D])
def test_zero_deviation_on_the_path(depth):
    f = figures(tip_pose(0, 0, depth), D)
    assert f.lateral == 0 and f.angle == 0
    assert f.depth == depth and f.remaining == pytest.approx(D - depth)
    assert f.apex_deviation == pytest.approx(D - depth)
    assert f.apex_lateral == 0 and f.entry_lateral == 0


def test_known_offsets():
    f = figures(tip_pose(0.0003, -0.0004, 0.006, tilt=math.radians(5), azimuth=0.0), D)
    assert f.lateral == pytest.approx(0.0005)
    assert f.depth == pytest.approx(0.006) and f.remaining == pytest.approx(0.004)
    assert f.angle == pytest.approx(math.radians(5))
    assert f.apex_deviation == pytest.approx(math.sqrt(0.0003**2 + 0.0004**2 + 0.004**2))
    # drill line: x grows by tan(5°) per metre of depth
    t = math.tan(math.radians(5))
    assert f.apex_lateral == pytest.approx(math.hypot(0.0003 + 0.004 * t, -0.0004))
    assert f.entry_lateral == pytest.approx(math.hypot(0.0003 - 0.006 * t, -0.0004))
    deep = figures(tip_pose(0, 0, 0.012), D)
    assert deep.remaining == pytest.approx(-0.002)  # too deep: negative remaining
    back = figures(tip_pose(0, 0, 0.002, tilt=math.radians(120)), D)
    assert back.angle == pytest.approx(math.radians(120))
    assert back.apex_lateral is None and back.entry_lateral is None


@settings(max_examples=40, deadline=None)
@given(
    st.floats(-0.003, 0.003),
    st.floats(-0.003, 0.003),
    st.floats(-0.005, 0.015),
    st.floats(0, 1.2),
    st.floats(-3.1, 3.1),
    st.floats(-3.1, 3.1),
)
def test_roll_about_the_drill_changes_nothing(x, y, z, tilt, azimuth, roll):
    T = tip_pose(x, y, z, tilt, azimuth)
    a = figures(T, D)
    b = figures(T @ se3.from_rotvec([0, 0, roll]), D)
    assert a.lateral == pytest.approx(math.hypot(x, y), abs=1e-15)
    assert a.angle == pytest.approx(tilt, abs=1e-9)
    for u, v in zip(a, b):
        assert u == pytest.approx(v, abs=1e-12)


def make_guide(rng, **kw):
    T_ct_path = se3.random_transform(rng, max_translation=0.05)
    T_ct_patient = se3.random_transform(rng, max_translation=0.1)
    T_tool_tip = se3.random_transform(rng, max_translation=0.12)
    T_cam_patient = se3.make_transform(None, [0.01, 0.02, 0.5]) @ se3.random_transform(
        rng, 0.5, 0.0
    )
    chain = TransformChain(T_ct_path, T_ct_patient, T_tool_tip)

    def tool_for(T_path_tip):
        return (
            T_cam_patient @ se3.invert(chain.T_path_patient) @ T_path_tip @ se3.invert(T_tool_tip)
        )

    return Guide(chain, D, **kw), T_cam_patient, tool_for


def test_end_to_end_through_the_chain():
    guide, T_cam_patient, tool_for = make_guide(np.random.default_rng(1))
    T = tip_pose(0.001, 0.0, 0.008, tilt=math.radians(3), azimuth=math.pi / 2)
    g = guide.update(
        MarkerPose.from_matrix("T", T_cam_patient, 1.00),
        MarkerPose.from_matrix("L", tool_for(T), 0.99),
        now=1.01,
    )
    assert g.valid and g.status is GuidanceStatus.OK
    np.testing.assert_allclose(g.T_path_tip, T, atol=1e-12)
    assert g.figures.lateral == pytest.approx(0.001, abs=1e-12)
    assert g.figures.depth == pytest.approx(0.008, abs=1e-12)
    assert g.figures.angle == pytest.approx(math.radians(3), abs=1e-9)
    assert g.age == pytest.approx(0.02)


def test_statuses():
    guide, Tp, tool_for = make_guide(np.random.default_rng(2))
    Tt = tool_for(tip_pose(0, 0, 0.005))
    ok_p, ok_t = MarkerPose.from_matrix("T", Tp, 10.0), MarkerPose.from_matrix("L", Tt, 10.0)
    assert guide.update(ok_p, ok_t, 10.049).status is GuidanceStatus.OK  # 49 ms old
    stale = guide.update(ok_p, ok_t, 10.051)
    assert stale.status is GuidanceStatus.STALE and not stale.valid
    assert stale.figures is not None and stale.age == pytest.approx(0.051)
    miss_p, miss_t = MarkerPose.missing("T", 10.0), MarkerPose.missing("L", 10.0)
    assert guide.update(miss_p, ok_t, 10.0).status is GuidanceStatus.MISSING_PATIENT
    assert guide.update(ok_p, miss_t, 10.0).status is GuidanceStatus.MISSING_TOOL
    both = guide.update(miss_p, miss_t, 10.0)
    assert both.status is GuidanceStatus.MISSING_BOTH and both.figures is None and both.age is None
    amb = MarkerPose("L", MarkerStatus.AMBIGUOUS, None, math.nan, (), 10.0)
    assert guide.update(ok_p, amb, 10.0).status is GuidanceStatus.MISSING_TOOL
    partial = MarkerPose("L", MarkerStatus.PARTIAL, Tt, 1e-4, (0, 1, 3), 10.0)
    assert guide.update(ok_p, partial, 10.0).valid
    mono = MarkerPose("T", MarkerStatus.MONOCULAR, Tp, 1e-4, (0, 1, 2, 3, 4), 10.0)
    assert guide.update(mono, ok_t, 10.0).status is GuidanceStatus.DEGRADED
    strict, *_ = make_guide(np.random.default_rng(2), max_age=0.2, accepted=("ok",))
    assert strict.update(ok_p, ok_t, 10.15).valid
    assert strict.update(ok_p, partial, 10.0).status is GuidanceStatus.DEGRADED


def test_refusals():
    guide, Tp, _ = make_guide(np.random.default_rng(3))
    with pytest.raises(InputError, match="planned_depth: got 0, expected > 0 m"):
        figures(np.eye(4), 0.0)
    with pytest.raises(TransformError, match="T_path_tip"):
        figures(np.eye(4) * 2, D)
    with pytest.raises(InputError, match=r"planned_depth: got -0\.01"):
        Guide(guide.chain, -0.01)
    with pytest.raises(InputError, match="max_age: got 0"):
        Guide(guide.chain, D, max_age=0)
    with pytest.raises(InputError, match="accepted: got"):
        Guide(guide.chain, D, accepted=("fine",))
    p = MarkerPose.from_matrix("T", Tp, 0.0)
    with pytest.raises(InputError, match="tool: got ndarray, expected a MarkerPose"):
        guide.update(p, np.eye(4), 0.0)
    with pytest.raises(InputError, match="now: got nan"):
        guide.update(p, p, math.nan)
    bad = MarkerPose.from_matrix("L", np.diag([1.0, 1.0, 1.5, 1.0]), 0.0)
    with pytest.raises(TransformError, match="T_cam_tool"):
        guide.update(p, bad, 0.0)


def test_guide_from_a_chain_in_millimetres():
    T1 = se3.make_transform(se3.from_rotvec([0.1, 0.2, 0.0])[:3, :3], (0.01, 0.02, 0.03))
    T2 = se3.make_transform(None, (0.0, -0.1, 0.02))
    info = {"T_ct_path": se3.to_mm(T1), "T_ct_patient": se3.to_mm(T2),
            "T_tool_tip": se3.to_mm(T2), "planned_depth_mm": 10.5}  # fmt: skip
    g = guide_from_mm(info)
    ref = Guide(TransformChain(T1, T2, T2), 0.0105)
    assert g.planned_depth == pytest.approx(0.0105)
    assert np.allclose(g.chain.T_path_patient, ref.chain.T_path_patient, atol=1e-15)
    assert guide_from_mm(None) is None and guide_from_mm({}) is None
    with pytest.raises(InputError, match="replay chain"):
        guide_from_mm({"T_ct_path": info["T_ct_path"]}, field="replay chain")
