"""robot.sim.arm_errors: the arm as built, a perturbed URDF copy."""

import math

import numpy as np
import pytest

from planning.errors import InputError
from robot.model import RobotModel
from robot.sim.arm_errors import perturbed_arm


@pytest.fixture(scope="module")
def nominal():
    return RobotModel()


def test_no_error_is_an_exact_copy(nominal, tmp_path):
    arm = perturbed_arm(np.random.default_rng(0), out_dir=tmp_path)
    q = nominal.neutral()
    np.testing.assert_allclose(RobotModel(arm.urdf).forward(q), nominal.forward(q), atol=1e-12)
    assert arm.bur_length_error == 0.0 and max(map(abs, arm.joint_offsets.values())) == 0.0


def test_the_bur_error_moves_the_tip_along_the_drill(nominal, tmp_path):
    arm = perturbed_arm(np.random.default_rng(3), bur_length_error=0.5e-3, out_dir=tmp_path)
    q = nominal.neutral()
    T0, T1 = nominal.forward(q), RobotModel(arm.urdf).forward(q)
    assert 0.0 < abs(arm.bur_length_error) <= 0.5e-3
    np.testing.assert_allclose(T1[:3, 3] - T0[:3, 3], arm.bur_length_error * T0[:3, 2], atol=1e-12)


def test_kinematic_errors_are_seeded_and_of_the_stated_size(nominal, tmp_path):
    kw = dict(joint_offset=math.radians(0.015), link_length_error=75e-6)
    a = perturbed_arm(np.random.default_rng(7), out_dir=tmp_path / "a", **kw)
    b = perturbed_arm(np.random.default_rng(7), out_dir=tmp_path / "b", **kw)
    assert a.joint_offsets == b.joint_offsets and len(a.joint_offsets) == 7
    s = a.summary()
    assert 0.002 < s["joint_offset_rms_deg"] < 0.04 and 0.01 < s["origin_error_rms_mm"] < 0.2
    q = nominal.neutral()
    d = np.linalg.norm(RobotModel(a.urdf).forward(q)[:3, 3] - nominal.forward(q)[:3, 3])
    assert 1e-6 < d < 1e-3


def test_negative_magnitudes_are_refused(tmp_path):
    with pytest.raises(InputError, match="joint_offset"):
        perturbed_arm(np.random.default_rng(0), joint_offset=-1.0, out_dir=tmp_path)
