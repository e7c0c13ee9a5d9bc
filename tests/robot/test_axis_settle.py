"""robot.axis_settle: consecutive consistent frames, and the loop's trust gate."""

import math

import numpy as np
import pytest

from planning.errors import InputError
from planning.se3 import from_rotvec
from robot.axis_settle import SettleCounter, TrustGate


def test_the_count_grows_on_consistent_frames_and_restarts_on_a_jump_or_a_gap():
    c = SettleCounter(lateral=1e-4, along=2e-4, angle=math.radians(0.2))
    T = np.eye(4)
    assert c.update(T) == 0  # the first frame is the reference
    for k in range(1, 4):
        T = T.copy()
        T[:3, 3] += (5e-5, 0.0, 1e-4)  # within 0.1 mm across and 0.2 mm along
        assert c.update(T) == k
    jumped = T.copy()
    jumped[:3, 3] += (2e-4, 0.0, 0.0)  # 0.2 mm across: inconsistent
    assert c.update(jumped) == 0
    assert c.update(jumped @ from_rotvec((0.0, math.radians(0.1), 0.0))) == 1
    assert c.update(jumped @ from_rotvec((0.0, math.radians(0.5), 0.0))) == 0  # turned
    assert c.update(None) == 0 and c.update(jumped) == 0  # a marker missing: afresh
    assert c.update(jumped, restarted=True) == 0


def test_the_gate_trusts_again_only_after_settle_frames():
    g = TrustGate(settle_frames=3)
    assert g.update(True, 0) == (True, True)  # never untrusted: fresh at once
    assert g.update(False, 10) == (False, False)
    assert g.update(True, 2) == (False, False)  # trusted but not settled yet
    assert g.update(True, 3) == (True, True)
    assert g.update(True, 0) == (True, True)  # settled stays until untrusted again


@pytest.mark.parametrize("bad", [0, 101, 2.5, True])
def test_bad_settle_frames(bad):
    with pytest.raises(InputError, match="settle_frames"):
        TrustGate(bad)
