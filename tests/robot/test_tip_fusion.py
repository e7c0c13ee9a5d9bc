"""robot.tip_fusion: the optical tip served, the kinematic tip kept as a cross-check."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from navigation.markers.pose import MarkerStatus
from planning.errors import InputError
from planning.se3 import invert, make_transform
from robot.loop import AxisEstimate
from robot.model import RobotModel
from robot.tip_fusion import FusedAxis, FusionConfig
from robot.tracked_axis import TrackedFrame


class StubTracked:
    """A tracked axis whose tool pose puts the optical tip ``offset`` from the kinematic one."""

    tool_role = "tool"

    def __init__(self, model: RobotModel, offset: np.ndarray) -> None:
        self.model, self.offset = model, offset
        self.T_base_cam = make_transform(None, (0.0, 0.5, 0.5))
        self.frames, self.last_frame = 0, None
        self.T_path = make_transform(None, (0.4, 0.0, 0.3))
        self.camera_hold = False
        self.feed = SimpleNamespace(period=1.0 / 48.0)

    def estimate(self, t: float, q: np.ndarray) -> AxisEstimate:
        T_opt = self.model.forward(q, "tip")
        T_opt[:3, 3] += self.offset
        T_cam_tool = invert(self.T_base_cam) @ T_opt  # T_tool_tip = identity
        pose = SimpleNamespace(status=MarkerStatus.OK, T_cam_marker=T_cam_tool, timestamp=t)
        self.frames += 1
        self.last_frame = TrackedFrame(t, {"tool": pose}, np.array(q))
        return AxisEstimate(self.T_path, 0.0, 0.0)


def test_the_served_axis_moves_by_the_filtered_correction():
    model = RobotModel()
    c = np.array([3e-4, -2e-4, 1e-4])
    stub = StubTracked(model, c)
    q = model.neutral()
    model.update(q)
    stub.T_path = make_transform(None, model.p_tip + np.array([0.0, 0.0, 0.01]))  # tip above
    fused = FusedAxis(stub, model, np.eye(4), FusionConfig(tau=0.1))
    for k in range(200):
        est = fused.estimate(k / 48.0, q)
    np.testing.assert_allclose(est.T_base_path[:3, 3], stub.T_path[:3, 3] - c, atol=1e-9)
    np.testing.assert_allclose(est.T_base_path[:3, :3], np.eye(3), atol=1e-9)
    chk = fused.cross_check
    assert chk.used and math.isclose(chk.discrepancy, float(np.linalg.norm(c)), rel_tol=1e-9)
    np.testing.assert_allclose(chk.p_optical - chk.p_kinematic, c, atol=1e-12)
    assert fused.summary()["frames"] == 200


def test_disabled_fusion_serves_the_kinematic_tip_and_outliers_are_not_folded():
    model = RobotModel()
    stub = StubTracked(model, np.array([0.01, 0.0, 0.0]))  # 10 mm: an outlier
    fused = FusedAxis(stub, model, np.eye(4), FusionConfig(max_discrepancy=5e-3))
    est = fused.estimate(0.0, model.neutral())
    assert not fused.cross_check.used and not fused.initialized
    np.testing.assert_allclose(est.T_base_path, stub.T_path)
    off = FusedAxis(StubTracked(model, np.array([1e-4, 0, 0])), model, np.eye(4),
                    FusionConfig(enabled=False))  # fmt: skip
    np.testing.assert_allclose(off.estimate(0.0, model.neutral()).T_base_path, stub.T_path)
    assert off.initialized


def test_config_is_checked():
    with pytest.raises(InputError, match="tau"):
        FusionConfig(tau=0.0)
    with pytest.raises(InputError, match="max_discrepancy"):
        FusionConfig(max_discrepancy=-1.0)
    with pytest.raises(InputError, match=r"FusionConfig\.freeze_depth"):
        FusionConfig(freeze_depth=math.nan)
    with pytest.raises(InputError, match=r"FusionConfig\.freeze_depth"):
        FusionConfig(freeze_depth=math.inf)
    with pytest.raises(InputError, match=r"FusionConfig\.freeze_depth"):
        FusionConfig(freeze_depth=0.5)
    assert FusionConfig(freeze_depth=-1e-3).freeze_depth == -1e-3


def test_the_filter_goes_on_after_a_freeze_or_a_gap():
    """The first frame folded after 2 s frozen in bone (or a 2 s gap) moves the correction by
    one frame period's gain, not onto that one raw frame."""
    model = RobotModel()
    q = model.neutral()
    model.update(q)
    above = make_transform(None, model.p_tip + np.array([0.0, 0.0, 0.01]))
    below = make_transform(None, model.p_tip - np.array([0.0, 0.0, 0.01]))
    tau, period = 0.5, 1.0 / 48.0
    a = 1.0 - math.exp(-period / tau)
    for freeze in (True, False):
        stub = StubTracked(model, np.array([1e-4, 0.0, 0.0]))
        stub.T_path = above
        fused = FusedAxis(stub, model, np.eye(4), FusionConfig(tau=tau))
        fused.estimate(0.0, q)
        np.testing.assert_allclose(fused.c, (1e-4, 0, 0), atol=1e-12)
        if freeze:  # 2 s in bone: frames not folded
            stub.T_path = below
            for k in range(1, 96):
                fused.estimate(k * period, q)
            assert fused.frozen and not fused.cross_check.used
            stub.T_path = above
        t = 96 * period  # (without the freeze: the next frame 2 s after the first)
        stub.offset = np.array([5e-4, 0.0, 0.0])  # one noisy frame
        fused.estimate(t, q)
        assert fused.cross_check.used
        np.testing.assert_allclose(fused.c, (1e-4 + a * 4e-4, 0, 0), atol=1e-12)
        assert fused.c[0] < 1.2e-4  # not 0.5 mm: the filter went on


def test_the_correction_is_held_while_the_tip_is_in_bone():
    model = RobotModel()
    q = model.neutral()
    model.update(q)
    stub = StubTracked(model, np.array([1e-4, 0.0, 0.0]))
    stub.T_path = make_transform(None, model.p_tip - np.array([0.0, 0.0, 0.01]))  # 10 mm deep
    fused = FusedAxis(stub, model, np.eye(4), FusionConfig(tau=0.1))
    fused.estimate(0.0, q)  # the first frame initialises
    stub.offset = np.array([5e-4, 0.0, 0.0])  # the arm deflects under the thrust
    for k in range(1, 50):
        est = fused.estimate(k / 48.0, q)
    assert fused.frozen and not fused.cross_check.used
    np.testing.assert_allclose(fused.c, (1e-4, 0, 0), atol=1e-12)
    np.testing.assert_allclose(est.T_base_path[:3, 3], stub.T_path[:3, 3] - (1e-4, 0, 0), atol=1e-9)


def test_the_camera_estimate_is_held_with_the_correction_in_bone():
    """FusedAxis sets the tracked axis's camera hold while the tip is in bone, clears it
    above the entry, and leaves it alone with ``hold_camera_in_bone`` off."""
    model = RobotModel()
    q = model.neutral()
    model.update(q)
    stub = StubTracked(model, np.array([1e-4, 0.0, 0.0]))
    fused = FusedAxis(stub, model, np.eye(4), FusionConfig(tau=0.1))
    stub.T_path = make_transform(None, model.p_tip + np.array([0.0, 0.0, 0.01]))  # above
    fused.estimate(0.0, q)
    fused.estimate(0.02, q)
    assert not fused.frozen and not stub.camera_hold
    stub.T_path = make_transform(None, model.p_tip - np.array([0.0, 0.0, 0.01]))  # in bone
    fused.estimate(0.04, q)
    assert fused.frozen and stub.camera_hold
    stub.T_path = make_transform(None, model.p_tip + np.array([0.0, 0.0, 0.01]))  # out again
    fused.estimate(0.06, q)
    assert not stub.camera_hold
    off = StubTracked(model, np.zeros(3))
    off.T_path = make_transform(None, model.p_tip - np.array([0.0, 0.0, 0.01]))
    f2 = FusedAxis(off, model, np.eye(4), FusionConfig(hold_camera_in_bone=False))
    f2.estimate(0.0, q)
    f2.estimate(0.02, q)
    assert f2.frozen and not off.camera_hold


def test_the_history_is_bounded_and_the_predictors_replay_carries_on(monkeypatch):
    """A station runs for hours: the cross-checks kept stay within 2·HISTORY, and the served
    predictor's replay of the filter (FusionFilterState) continues across the trimming with
    the numbers it would have had on the whole history."""
    import robot.tip_fusion as tf
    from robot.served_uncertainty import FusionFilterState

    monkeypatch.setattr(tf, "HISTORY", 10)
    model = RobotModel()
    q = model.neutral()
    model.update(q)
    stub = StubTracked(model, np.array([1e-4, 0.0, 0.0]))
    stub.feed = SimpleNamespace(period=1 / 48)
    stub.T_path = make_transform(None, model.p_tip + np.array([0.0, 0.0, 0.01]))  # above
    fused = FusedAxis(stub, model, np.eye(4), FusionConfig(tau=0.1))
    state, whole = FusionFilterState(), []
    for k in range(95):
        fused.estimate(k / 48.0, q)
        whole.append(fused.cross_check)
        state.update(fused)  # incrementally, as the predictor does per frame
        assert len(fused.history) <= 20
    assert fused.history_offset + len(fused.history) == 95 and fused.history_offset > 0
    assert fused.history == whole[fused.history_offset :]
    ref = SimpleNamespace(history=whole, config=fused.config, tracked=stub)
    assert state.ratio == pytest.approx(FusionFilterState().update(ref).ratio, rel=1e-12)
