"""robot.clock_offset: the camera–robot clock offset from the tool's motion, known answers."""

import numpy as np
import pytest

from planning.errors import InputError, ShapeError
from robot.clock_offset import estimate_clock_offset


def _path(t):
    """A tip approaching at 20–40 mm/s along a curve [m]."""
    return np.stack([0.03 * np.sin(1.2 * t), 0.02 * np.cos(0.9 * t), -0.015 * t], axis=1)


@pytest.mark.parametrize("delta", [0.003, -0.004, 0.0])
def test_the_offset_is_found_from_noisy_optical_tips(delta):
    rng = np.random.default_rng(4)
    tj = np.arange(0.0, 2.0, 1e-3)
    exposure = np.arange(0.05, 1.95, 1 / 48)
    bias = np.array([2e-4, -1e-4, 3e-4])  # the arm's model error: the correction
    p_opt = _path(exposure) + bias + rng.normal(0.0, 30e-6, (len(exposure), 3))
    est = estimate_clock_offset(exposure + delta, p_opt, tj, _path(tj))
    assert est.observable and est.frames > 80
    assert est.offset == pytest.approx(delta, abs=0.5e-3)
    assert est.sigma < 0.5e-3 and abs(est.offset - delta) < 4 * est.sigma + 1e-4
    assert est.residual_rms < 60e-6
    assert est.to_dict()["offset_ms"] == pytest.approx(est.offset * 1e3)


def test_a_still_arm_does_not_make_the_offset_observable():
    tj = np.arange(0.0, 1.0, 1e-3)
    still = np.tile([0.1, 0.2, 0.3], (len(tj), 1))
    s = np.arange(0.1, 0.9, 1 / 48)
    rng = np.random.default_rng(1)
    est = estimate_clock_offset(s, still[: len(s)] + rng.normal(0, 3e-5, (len(s), 3)), tj, still)
    assert not est.observable


def test_bad_inputs_are_refused():
    tj = np.arange(0.0, 1.0, 1e-3)
    with pytest.raises(ShapeError, match="p_optical"):
        estimate_clock_offset(np.zeros(5), np.zeros((4, 3)), tj, _path(tj))
    with pytest.raises(InputError, match="frames"):
        estimate_clock_offset([0.5, 0.6], _path(np.array([0.5, 0.6])), tj, _path(tj))
    with pytest.raises(InputError, match="max_offset"):
        estimate_clock_offset([0.5], _path(np.array([0.5])), tj, _path(tj), max_offset=-1.0)


def test_a_trial_applies_the_estimated_offset_once_the_approach_made_it_observable():
    """A camera 8 ms behind the robot's clock: the closed-loop trial estimates the offset over
    the approach and, just after it, puts the tracked axis's stamps on the robot's clock (the
    ages right from then on); the hole still completes."""
    import dataclasses

    pytest.importorskip("pybullet")
    from navigation.sim.error_model import ErrorModel
    from robot.sim import fault_campaign
    from robot.sim.closed_loop import ClosedLoopTrial
    from robot.supervisor import State

    cfg = dataclasses.replace(
        fault_campaign._config(0), errors=ErrorModel(camera_clock_offset_ms=-8.0), max_time=4.0
    )
    trial = ClosedLoopTrial(cfg)
    try:
        trial.prepare()
        applied = []
        while trial.supervisor.state not in (State.DONE, State.FAULT) and len(applied) < 4000:
            trial.tick()
            applied.append((trial.supervisor.state, trial.tracked.clock_offset))
        result = trial.result()
    finally:
        trial.close()
    assert all(off == 0.0 for st, off in applied if st is State.APPROACH)  # not yet observable
    offset = applied[-1][1]
    fig = result.guidance["clock_offset"]  # the estimate the loop applied (robot.clock_sync)
    assert fig["observable"] and fig["applied"]
    assert fig["offset_ms"] == pytest.approx(offset * 1e3, abs=1e-9)
    # within its own standard error of the truth (one approach: a few ms)
    assert fig["sigma_ms"] < 10.0
    assert abs(offset * 1e3 - -8.0) < 3.0 * fig["sigma_ms"] + 0.5
    assert result.completed
