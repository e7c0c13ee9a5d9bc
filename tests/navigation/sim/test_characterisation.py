"""The simulated characterisation motion (navigation.sim.characterisation)."""

import math

import numpy as np
import pytest

from navigation.markers.rigid import rigid_fit
from navigation.sim.calibration import CalibrationConfig
from navigation.sim.characterisation import (
    ROLES,
    CharacterisationMotion,
    characterise_markers,
    motion_poses,
)
from navigation.sim.error_model import ErrorModel
from navigation.sim.world import SimWorld
from planning import se3
from planning.errors import InputError


@pytest.fixture(scope="module")
def world():
    """Markers as manufactured, the renderer's rig: the characterisation then converges to
    the truth (with a calibrated rig it converges to the markers as that rig measures them,
    e.g. scaled by the board's print error — what the tracker needs, not the truth)."""
    return SimWorld.default(3, errors=ErrorModel.realistic().without("stereo_calibration"))


def _gauge_error(leds, design, true):
    """RMS distance [m] of ``leds`` from the TRUE as-built LEDs in the design's frame."""
    T = rigid_fit(design.leds, true.leds).T_a_b
    return float(np.sqrt(np.mean(np.sum((leds - se3.apply(T, true.leds)) ** 2, axis=1))))


def test_characterised_markers_are_closer_to_the_truth_than_the_design(world):
    motion = CharacterisationMotion(frames=60)
    chars, t = characterise_markers(world, world.tracker(), motion, np.random.default_rng(0), -9.0)
    assert set(chars) == set(ROLES)
    assert t == pytest.approx(-9.0 + 3 * 60 / motion.camera_fps)
    for role, c in chars.items():
        design, true = world.markers[role], world.true_markers[role]
        assert c.frames >= 50 and c.geometry.name == design.name
        before = _gauge_error(design.leds, design, true)
        after = _gauge_error(c.geometry.leds, design, true)
        assert after < 0.5 * before, role
        assert c.tolerance < 0.02e-3  # per axis, against the 0.05 mm as built


def test_motion_poses_turn_about_the_marker_centre(world):
    poses = motion_poses(world, "patient", 20, np.random.default_rng(1), math.radians(30))
    c = world.markers["patient"].leds.mean(axis=0)
    centres = np.array([se3.apply(T, c) for T in poses])
    np.testing.assert_allclose(centres - centres[0], 0.0, atol=1e-12)
    with pytest.raises(InputError, match="role: got hand, expected tool / digitizer / patient"):
        motion_poses(world, "hand", 3, np.random.default_rng(1), 0.1)


def test_the_switch_and_its_settings():
    cfg = CalibrationConfig()
    assert cfg.characterise_markers and cfg.motion() == CharacterisationMotion()
    with pytest.raises(InputError, match="characterise_markers: got yes, expected True or False"):
        CalibrationConfig(characterise_markers="yes")
    with pytest.raises(InputError, match="characterise_frames: got 5, expected an integer"):
        CalibrationConfig(characterise_frames=5)
    with pytest.raises(InputError, match="characterise_tilt: got 2, expected 0–60°"):
        CalibrationConfig(characterise_tilt=2.0)
