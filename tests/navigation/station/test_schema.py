"""Station messages (navigation.station.schema) and the per-frame state (state)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from navigation.guidance.banner import BannerConfig, TrackState
from navigation.guidance.chain import TransformChain
from navigation.guidance.guide import Guide
from navigation.markers.pose import MarkerPose
from navigation.station.scene import StationScene, letter, view_table
from navigation.station.schema import (
    FrameState,
    MarkerView,
    frame_message,
    hello_message,
    validate_message,
)
from navigation.station.state import RateMeter, StationState
from navigation.tracking.pose_source import PoseFrame
from planning import se3
from planning.errors import InputError
from planning.phantom import make_phantom

MM = 1e-3
ROLES = {"tool": "T", "patient": "L"}


def _fs(**kw) -> FrameState:
    base = dict(
        seq=3, t=1.25, loop_hz=47.9, step="navigation", status="ok", valid=True,
        lateral=0.00042, angle=math.radians(1.5), depth=0.004, remaining=0.0065, age=0.02,
        tip_path=np.array([0.0003, -0.0003, 0.004]), apex_xy=np.array([0.001, 0.0]),
        tip_ct=np.array([0.04, -0.015, -0.055]), axis_ct=np.array([0.0, 0.0, -1.0]),
        banner=TrackState.ON_TRACK, zone=None,
        markers=(MarkerView("tool", "T", "ok", 0.0, False), MarkerView("patient", "L", "missing", None, True)),
    )  # fmt: skip
    base.update(kw)
    return FrameState(**base)


def test_frame_message_units_and_validity():
    msg = frame_message(_fs(), 1.7e12)
    assert validate_message(json.loads(json.dumps(msg))) == "frame"
    g = msg["guidance"]
    assert g["lateral_mm"] == pytest.approx(0.42)
    assert g["angle_deg"] == pytest.approx(1.5)
    assert g["depth_mm"] == pytest.approx(4.0)
    assert g["remaining_mm"] == pytest.approx(6.5)
    assert g["age_ms"] == pytest.approx(20.0)
    assert g["tip_path_mm"] == pytest.approx([0.3, -0.3, 4.0])
    assert msg["banner"] == {"state": "on_track", "text": "ON TRACK"}
    assert msg["markers"][1] == {"role": "patient", "name": "L", "status": "missing",
                                 "age_ms": None, "stale": True}  # fmt: skip


def test_frame_message_without_figures():
    msg = frame_message(
        _fs(valid=False, status="missing_tool", lateral=None, angle=None, depth=None,
            remaining=None, age=None, tip_path=None, apex_xy=None, tip_ct=None, axis_ct=None,
            banner=TrackState.TRACKING_LOST),
        0.0,
    )  # fmt: skip
    assert validate_message(msg) == "frame"
    assert msg["guidance"]["lateral_mm"] is None


@pytest.mark.parametrize(
    "mutate",
    [
        lambda m: m.pop("seq"),
        lambda m: m.update(v=99),
        lambda m: m.update(type="other"),
        lambda m: m["guidance"].update(lateral_mm=None),  # valid without figures
        lambda m: m["guidance"].update(valid=1),
        lambda m: m["guidance"].update(depth_mm=float("nan")),
        lambda m: m["guidance"].update(tip_ct_mm=[1.0, 2.0]),
        lambda m: m["banner"].update(state="maybe"),
        lambda m: m.update(zone="nowhere"),
        lambda m: m["markers"][0].pop("stale"),
        lambda m: m.update(markers="T"),
    ],
)
def test_validate_rejects(mutate):
    msg = frame_message(_fs(), 0.0)
    mutate(msg)
    with pytest.raises(InputError):
        validate_message(msg)


def test_hello_message_with_scene():
    ph = make_phantom()
    body = StationScene(ph.volume, ph.plan.implant()).message_body()
    msg = hello_message(body, ROLES, BannerConfig(), source="sim")
    assert validate_message(json.loads(json.dumps(msg))) == "hello"
    assert msg["thresholds"]["enter_lateral_mm"] == pytest.approx(0.5)
    assert msg["thresholds"]["exit_angle_deg"] == pytest.approx(3.0)
    plan = body["plan"]
    assert plan["planned_depth_mm"] == pytest.approx(ph.plan.implant().drill_depth / MM)
    assert {s["name"] for s in body["slices"]} == {"axial", "coronal", "sagittal"}
    for s in body["slices"]:
        assert len(s["data_b64"]) > 0 and len(s["corners_mm"]) == 4
    assert 100 < len(body["surface_mm"]) <= 6000
    assert validate_message(hello_message(None, ROLES, BannerConfig())) == "hello"


def test_orientation_letters():
    assert letter(np.array([1.0, 0.1, 0.0])) == "L"
    assert letter(np.array([0.0, -1.0, 0.2])) == "A"
    assert letter(np.array([0.0, 0.3, -1.0])) == "I"
    v = view_table()
    assert v["top"]["letters"] == {"right": "L", "left": "R", "top": "P", "bottom": "A"}
    assert v["front"]["letters"] == {"right": "L", "left": "R", "top": "S", "bottom": "I"}
    assert v["lateral"]["letters"] == {"right": "P", "left": "A", "top": "S", "bottom": "I"}
    with pytest.raises(InputError):
        letter(np.zeros(3))


def _guide() -> Guide:
    ph = make_phantom()
    imp = ph.plan.implant()
    T_ct_patient = se3.make_transform(None, (0.01, 0.02, 0.03))
    return Guide(TransformChain(imp.T_ct_path, T_ct_patient, np.eye(4)), float(imp.drill_depth))


def _poses_for(guide: Guide, T_path_tip: np.ndarray, t: float) -> dict[str, MarkerPose]:
    T_cam_patient = se3.make_transform(None, (0.0, 0.0, 0.5))
    T_cam_tool = T_cam_patient @ se3.invert(guide.chain.T_path_patient) @ T_path_tip
    return {"L": MarkerPose.from_matrix("L", T_cam_patient, t),
            "T": MarkerPose.from_matrix("T", T_cam_tool, t)}  # fmt: skip


def test_state_figures_tip_and_markers():
    guide = _guide()
    st = StationState(ROLES, guide)
    T = se3.make_transform(None, (0.0003, 0.0004, 0.004))
    fs = st.process(PoseFrame(1.0, _poses_for(guide, T, 1.0)), step="s")
    assert fs.valid and fs.status == "ok" and fs.step == "s" and fs.seq == 0
    assert fs.lateral == pytest.approx(0.0005)
    assert fs.depth == pytest.approx(0.004)
    assert fs.remaining == pytest.approx(guide.planned_depth - 0.004)
    assert fs.apex_xy == pytest.approx([0.0003, 0.0004])
    tip_ct = guide.chain.T_ct_path @ T
    assert fs.tip_ct == pytest.approx(tip_ct[:3, 3])
    assert [m.status for m in fs.markers] == ["ok", "ok"]
    assert validate_message(frame_message(fs, 0.0)) == "frame"


def test_state_marks_a_lost_marker_stale_after_max_age():
    guide = _guide()
    st = StationState(ROLES, guide)
    T = se3.make_transform(None, (0.0, 0.0, 0.002))
    st.process(PoseFrame(1.0, _poses_for(guide, T, 1.0)))
    poses = _poses_for(guide, T, 1.02)
    poses["T"] = MarkerPose.missing("T", 1.02)
    fs = st.process(PoseFrame(1.02, poses))
    tool = fs.markers[0]
    assert tool.status == "missing" and tool.age == pytest.approx(0.02) and not tool.stale
    assert fs.banner is TrackState.TRACKING_LOST and not fs.valid
    poses["T"] = MarkerPose.missing("T", 1.2)
    fs = st.process(PoseFrame(1.2, poses))
    assert fs.markers[0].stale and fs.markers[0].age == pytest.approx(0.2)
    assert fs.seq == 2


def test_state_without_guide_and_checks():
    st = StationState(ROLES)
    fs = st.process(PoseFrame(0.0, {}))
    assert fs.status == "no_plan" and fs.lateral is None
    assert all(m.stale and m.age is None for m in fs.markers)
    with pytest.raises(InputError):
        StationState({"tool": "T"})
    with pytest.raises(InputError):
        st.process("frame")  # type: ignore[arg-type]


def test_rate_meter():
    r = RateMeter(window=1.0)
    assert r.tick(0.0) is None
    rates = [r.tick(k / 50) for k in range(1, 200)]
    assert rates[-1] == pytest.approx(50.0, rel=1e-6)
    with pytest.raises(InputError):
        RateMeter(0.0)
