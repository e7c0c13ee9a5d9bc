"""robot.hold_targets: the lateral admittance's offset on the QP's target, taken off as the
target itself shows the same motion (the tracker catching up with the jaw), and fed forward
once."""

import numpy as np
import pytest

from planning.se3 import frame_from_z
from robot.hold_targets import CONSUME_JUMP, HoldTargets
from robot.lateral_admittance import LateralAdmittance
from robot.model import RobotModel
from robot.supervisor import State
from robot.target import PathTarget


@pytest.fixture(scope="module")
def model():
    m = RobotModel()
    m.update(np.zeros(m.nv))
    return m


def _holds(model, offset, velocity=(0.0, 0.0, 0.0)):
    adm = LateralAdmittance()
    adm.offset[:] = offset
    adm.velocity[:] = velocity
    target = PathTarget()
    return HoldTargets(target, model, adm), target, adm


def _axis(model, shift=(0.0, 0.0, 0.0)):
    """A path frame through the tip, its z the tip's, moved by ``shift`` [m, base]."""
    return frame_from_z(model.R_tip[:, 2], model.p_tip + np.asarray(shift))


def _across(model, v):
    z = model.R_tip[:, 2]
    v = np.asarray(v, dtype=float)
    u = v - (v @ z) * z
    return u / np.linalg.norm(u)


def test_the_targets_own_motion_is_taken_off_the_offset_tick_after_tick(model):
    """The target moving 0.3 mm per tick along a 1 mm offset: 0.3 mm taken each tick.  Before,
    the last tick's target was kept with the offset added to it (the same array), each tick's
    motion came out as minus the offset and nothing was ever taken: the offset stayed at the
    3 mm bound and the bur followed the tracked jaw on top of it (the fault campaign's jerks
    18 of seed 0 and 10 of seed 1: 0.55 mm sideways)."""
    u = _across(model, (1.0, 0.0, 0.0))
    holds, target, adm = _holds(model, 1e-3 * u)
    for i in range(3):
        target.set(_axis(model, 0.3e-3 * i * u), validate=False)
        holds.apply_offset(State.RETRACT)
        assert float(np.linalg.norm(adm.offset)) == pytest.approx(1e-3 - 0.3e-3 * i, abs=1e-9)
    # the target as the QP gets it: its own pose plus what is left of the offset
    np.testing.assert_allclose(target.origin, model.p_tip + 0.6e-3 * u + 0.4e-3 * u, atol=1e-9)


def test_a_tracked_frames_step_is_consumed_a_re_anchoring_is_not(model):
    """A 60 Hz frame of a jaw moving at 80 mm/s steps the tracked axis 1.33 mm: a motion
    (CONSUME_JUMP 2 mm; it was 0.5 mm, below that step); a 3 mm jump is a re-anchoring."""
    u = _across(model, (0.0, 1.0, 0.0))
    step = 0.08 / 60.0
    assert step < CONSUME_JUMP < 3e-3
    for jump, left in ((step, 3e-3 - step), (3e-3, 3e-3)):
        holds, target, adm = _holds(model, 3e-3 * u)
        target.set(_axis(model), validate=False)
        holds.apply_offset(State.RETRACT)
        target.set(_axis(model, jump * u), validate=False)
        holds.apply_offset(State.RETRACT)
        assert float(np.linalg.norm(adm.offset)) == pytest.approx(left, abs=1e-9)


def test_the_velocity_the_offset_gave_up_is_not_fed_forward_twice(model):
    """The target moving at 50 mm/s along the offset, which it consumes: the QP's feed-forward
    is the admittance's own velocity (the sum's rate), not 50 mm/s on top of it; across the
    offset the target's velocity is kept."""
    u = _across(model, (1.0, 0.0, 0.0))
    w = _across(model, np.cross(model.R_tip[:, 2], u))
    v_t = 0.05 * u + 0.01 * w
    holds, target, adm = _holds(model, 2e-3 * u, velocity=0.03 * u)
    target.set(_axis(model), velocity=v_t, validate=False)
    holds.apply_offset(State.RETRACT)
    target.set(_axis(model, 0.05e-3 * u), velocity=v_t, validate=False)
    holds.apply_offset(State.RETRACT)
    assert float(np.linalg.norm(adm.offset)) < 2e-3  # consumed
    np.testing.assert_allclose(target.v_f, 0.03 * u + 0.01 * w, atol=1e-12)
