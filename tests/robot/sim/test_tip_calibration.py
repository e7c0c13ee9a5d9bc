"""robot.sim.tip_calibration: the drill tip calibrated on a divot, verified, or refused."""

import dataclasses

import numpy as np
import pytest

from navigation.sim.error_model import ErrorModel
from planning.errors import CalibrationError
from planning.se3 import invert
from robot.model import RobotModel
from robot.sim import tip_calibration as tc
from robot.sim.scene import RobotScene


@pytest.fixture(scope="module")
def scene(request):
    # only the drill is off (0.5 mm bur range): exact camera, markers and arm
    errors = dataclasses.replace(ErrorModel.ideal(), bur_length_error_mm=0.5)
    sc = RobotScene(seed=2, errors=errors)
    sc.world.step(20)
    request.addfinalizer(sc.close)
    return sc


def test_markers_built_to_their_design_are_not_characterised(scene):
    # the ideal model's LEDs are the design: the scene skips the characterisation (unchanged)
    assert scene.characterisation is None and scene.led_tolerance is None
    assert scene.markers == scene.design_markers == scene.true_markers


def test_the_calibrated_tip_is_the_drill_in_the_chuck(scene, monkeypatch):
    monkeypatch.setattr(tc, "PIVOT_POSES", 12)
    monkeypatch.setattr(tc, "PIVOT_FRAMES", 2)
    model = RobotModel()
    entry = scene.phantom.plan.implant().entry
    cal = tc.calibrate_tip(scene, model, scene.T_flange_tool, entry, np.random.default_rng(0))
    w = scene.world
    true = invert(w.link_pose("tool")) @ w.link_pose("tip")
    assert np.linalg.norm(cal.T_tool_tip[:3, 3] - true[:3, 3]) < 0.1e-3
    assert abs(cal.verify_axial) < 0.1e-3
    assert abs(cal.design_axial + scene.arm.bur_length_error) < 0.1e-3  # the URDF tip is short
    model.update(w.joint_state().q)
    assert np.linalg.norm(model.p_tip - w.link_pose("tip")[:3, 3]) < 0.1e-3


def test_a_bur_off_beyond_the_limit_refuses_to_start(scene, monkeypatch):
    monkeypatch.setattr(tc, "PIVOT_POSES", 12)
    monkeypatch.setattr(tc, "PIVOT_FRAMES", 2)
    model = RobotModel()
    tip0 = model.forward(model.neutral())
    entry = scene.phantom.plan.implant().entry
    with pytest.raises(CalibrationError, match=r"drill verification on the divot.*along the bur"):
        tc.calibrate_tip(
            scene, model, scene.T_flange_tool, entry, np.random.default_rng(0), limit=1e-9
        )
    np.testing.assert_allclose(model.forward(model.neutral()), tip0)  # the model untouched
