"""A freehand session's figures from its trace: the tracked tip's error and the 95 % bound's
coverage, over all frames and at the entry (navigation.sim.freehand_result)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from navigation.sim import freehand
from navigation.sim.freehand_result import FreehandResult, TraceFrame
from planning import se3


class _Bound:
    """A predicted bound of radius ``r`` [m] (stands in for a TipUncertainty)."""

    def __init__(self, r: float) -> None:
        self.r = r

    def contains(self, e) -> bool:
        return bool(np.linalg.norm(e) <= self.r)


def _frame(t: float, z: float, err: float, bound: float | None) -> TraceFrame:
    """A frame with the true tip at depth ``z`` on the path (path = ct) and the tracked tip
    ``err`` off sideways."""
    true = se3.make_transform(np.eye(3), (0.0, 0.0, z))
    tracked = se3.make_transform(np.eye(3), (err, 0.0, z))
    return TraceFrame(t, tracked, None, true, "approach", {},
                      None if bound is None else _Bound(bound))  # fmt: skip


PLAN = np.eye(4)  #: the path frame is ct


def _result(trace, T_ct_path=PLAN) -> FreehandResult:
    n = len(trace)
    return FreehandResult(None, 1.0, n, n, 0, trace, np.zeros((0, 3)), None, T_ct_path=T_ct_path)


def test_tracking_error_and_coverage():
    trace = [
        _frame(0.0, -0.002, 1e-3, 2e-3),  # inside
        _frame(0.1, -0.001, 3e-3, 2e-3),  # outside
        _frame(0.2, 0.0005, 1e-3, 2e-3),  # inside, the first at the entry plane
        _frame(0.3, 0.001, 1e-3, None),  # no prediction
    ]
    res = _result(trace)
    np.testing.assert_allclose(res.tracking_error(), [1e-3, 3e-3, 1e-3, 1e-3])
    np.testing.assert_allclose(res.tracking_error(start=0.15), [1e-3, 1e-3])
    assert res.coverage_95() == pytest.approx(2 / 3)
    assert res.entry_covered() is True


def test_without_a_plan_frame_or_predictions():
    res = _result([_frame(0.0, 0.001, 1e-3, None)], T_ct_path=None)
    assert math.isnan(res.coverage_95()) and res.entry_covered() is None
    assert _result([_frame(0.0, -0.001, 1e-3, 2e-3)]).entry_covered() is None  # never reached


def test_the_session_module_still_exports_them():
    assert freehand.FreehandResult is FreehandResult and freehand.TraceFrame is TraceFrame
