"""The robot world's view of the patient motion: sampled on a grid, interpolated, swappable."""

import dataclasses
import math

import numpy as np
import pytest

from navigation.sim.patient_motion import Breathing, Jerk, PatientMotion, StaticJaw
from planning.errors import InputError
from planning.se3 import rotation_angle
from robot.sim.scene import SampledMotion


def test_exact_on_the_grid_and_close_in_between():
    m = PatientMotion.typical(2, jerk=True, duration=4.0, center=(-0.07, 0.0, 0.03))
    s = SampledMotion(m, grid=5e-3)
    for k in range(0, 800, 37):
        np.testing.assert_allclose(s.T_world_jaw(k * 5e-3), m.T_world_jaw(k * 5e-3), atol=1e-15)
    err = max(
        np.abs(s.T_world_jaw(t) - m.T_world_jaw(t)).max() for t in np.arange(0.0, 4.0, 1.3e-3)
    )
    assert err < 2e-6  # ≤ a·grid²/8 for a 1.5 mm jerk over ≥ 0.1 s
    assert s.is_still is False and s.rotates and np.array_equal(s.center, m.center)


def test_still_is_the_identity_and_the_motion_can_be_swapped():
    s = SampledMotion(PatientMotion.still())
    assert s.is_still
    np.testing.assert_array_equal(s.T_world_jaw(1.234), np.eye(4))
    s.motion = dataclasses.replace(s.motion, jerk_time=2.0, jerk_displacement=(0, 1e-3, 0))
    assert not s.is_still
    assert s.T_world_jaw(1.999)[1, 3] == 0.0
    assert s.T_world_jaw(3.0)[1, 3] == pytest.approx(1e-3, abs=1e-12)
    s.motion = Breathing((0, 0, 0), angle_amplitude=(2e-3, 0, 0), frequency=0.25)
    assert rotation_angle(s.T_world_jaw(1.0)) == pytest.approx(2e-3, rel=1e-6)
    s.motion = StaticJaw()
    np.testing.assert_array_equal(s.T_world_jaw(1.0), np.eye(4))


def test_bad_values_are_refused():
    with pytest.raises(InputError, match="grid"):
        SampledMotion(Jerk(1.0), grid=0.5)
    with pytest.raises(InputError, match="motion"):
        SampledMotion("breathing")
    with pytest.raises(InputError, match="t: got nan"):
        SampledMotion(Jerk(1.0)).T_world_jaw(math.nan)
