"""The station's uncertainty figures: the 95 % ellipse of a known covariance, the message
fields and their validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from navigation.guidance.banner import TrackState
from navigation.guidance.uncertainty import CHI2_95, TipUncertainty
from navigation.station.schema import FrameState, TipBounds, frame_message, validate_message
from navigation.station.state import tip_bounds
from planning.errors import InputError


def _unc(a: float, b: float, deg: float, sz: float) -> TipUncertainty:
    th = math.radians(deg)
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    cov = np.zeros((3, 3))
    cov[:2, :2] = R @ np.diag([a * a, b * b]) @ R.T
    cov[2, 2] = sz * sz
    return TipUncertainty(cov, {"tool": cov})


@pytest.mark.parametrize("deg", [0.0, 30.0, -60.0, 89.0])
def test_the_ellipse_of_a_rotated_covariance(deg):
    u = tip_bounds(_unc(0.3e-3, 0.1e-3, deg, 0.2e-3))
    k2 = math.sqrt(CHI2_95[2])
    assert u.ellipse_axes[0] == pytest.approx(k2 * 0.3e-3, rel=1e-9)
    assert u.ellipse_axes[1] == pytest.approx(k2 * 0.1e-3, rel=1e-9)
    assert math.degrees(u.ellipse_angle) == pytest.approx(deg, abs=1e-6)
    assert u.lateral_95 == pytest.approx(u.ellipse_axes[0], rel=1e-9)
    assert u.depth_95 == pytest.approx(1.959964 * 0.2e-3, rel=1e-6)


def _frame(bounds: TipBounds | None) -> FrameState:
    return FrameState(
        seq=3, t=0.1, loop_hz=48.0, step=None, status="ok", valid=True, lateral=1e-3,
        angle=0.01, depth=2e-3, remaining=8e-3, age=0.0, tip_path=np.zeros(3),
        apex_xy=np.zeros(2), tip_ct=np.zeros(3), axis_ct=np.array([0.0, 0.0, 1.0]),
        banner=TrackState.ON_TRACK, zone=None, markers=(), uncertainty=bounds,
    )  # fmt: skip


def test_the_frame_carries_the_bounds_in_mm():
    b = tip_bounds(_unc(0.3e-3, 0.1e-3, 30.0, 0.2e-3))
    msg = frame_message(_frame(b), 0.0)
    assert validate_message(msg) == "frame"
    u = msg["uncertainty"]
    assert u["lateral_95_mm"] == pytest.approx(b.lateral_95 * 1e3, abs=1e-3)
    assert u["depth_95_mm"] == pytest.approx(0.392, abs=1e-3)
    assert u["ellipse_deg"] == pytest.approx(30.0, abs=0.01)
    assert frame_message(_frame(None), 0.0)["uncertainty"] is None
    assert msg["robot"] is None


def test_a_bad_ellipse_is_refused():
    msg = frame_message(_frame(tip_bounds(_unc(0.3e-3, 0.1e-3, 0.0, 0.2e-3))), 0.0)
    msg["uncertainty"]["ellipse_mm"] = [0.5]
    with pytest.raises(InputError, match=r"frame\.uncertainty\.ellipse_mm"):
        validate_message(msg)
    msg["uncertainty"] = 3
    with pytest.raises(InputError, match=r"frame\.uncertainty"):
        validate_message(msg)
