"""robot.sim.scene with an error model: the arm as built, the camera, markers and rig."""

import numpy as np
import pytest

from navigation.markers.rigid import rigid_fit
from navigation.sim.error_model import ErrorModel
from planning import se3
from planning.errors import InputError
from robot.model import RobotModel
from robot.sim.scene import CHARACTERISED_ROLES, RobotScene


def _gauge_error(leds, design, true):
    """RMS distance [m] of ``leds`` from the TRUE as-built LEDs in the design's frame."""
    T = rigid_fit(design.leds, true.leds).T_a_b
    return float(np.sqrt(np.mean(np.sum((leds - se3.apply(T, true.leds)) ** 2, axis=1))))


def test_the_realistic_scene_applies_the_error_model():
    sc = RobotScene(seed=4, errors=ErrorModel.realistic())
    try:
        assert sc.feed.fps == 48.0 and sc.feed.latency == 0.02 and sc.feed.latency_jitter == 0.005
        assert sc.camera.centroid_noise_px == 0.1
        for role, g in sc.design_markers.items():
            d = np.abs(sc.true_markers[role].leds - g.leds)
            assert 0 < d.max() < 0.5e-3  # as manufactured, the tracker starts from the design
        # the markers characterised from the tracker's own points: the tracker knows them
        assert set(sc.characterisation) == set(CHARACTERISED_ROLES)
        known = {m.name: m for m in sc.tracker.markers}
        for role, c in sc.characterisation.items():
            design, true = sc.design_markers[role], sc.true_markers[role]
            assert sc.markers[role] is c.geometry and c.geometry.name == design.name
            assert known[design.name] is c.geometry
            assert c.frames >= 130  # of 144: the motion keeps every LED in view
            before = _gauge_error(design.leds, design, true)
            after = _gauge_error(c.geometry.leds, design, true)
            # closer to the truth; not all the way: the tracker's calibrated rig measures
            # the markers ~0.1 % off scale (the board's print error), which they then carry
            assert after < 0.8 * before, role
        assert sc.led_tolerance == max(c.tolerance for c in sc.characterisation.values())
        assert 0 < sc.led_tolerance < 0.02e-3  # per axis, against the maker's 0.05 mm
        np.testing.assert_array_equal(sc.patient_centroid, sc.markers["patient"].leds.mean(axis=0))
        assert sc.tracker_rig is not sc.rig and sc.tracker.rig is sc.tracker_rig
        # the truth is PyBullet's arm as built, not the controller's nominal model
        q = sc.world.joint_state().q
        d = np.linalg.norm(sc.world.link_pose("tip")[:3, 3] - RobotModel().forward(q)[:3, 3])
        assert 1e-6 < d < 2e-3
        # the registration is given the CT's beads; the tip seats on the reseated TRUE beads
        names = sc.phantom.plan.fiducial_names
        seat, ct = sc.fiducial_points(names)
        true = sc.phantom.plan.fiducial_points()
        assert 0 < np.abs(ct - true).max() < 0.1e-3
        moved = np.linalg.norm(seat - true, axis=1)
        assert 0.01e-3 < moved.max() < 1e-3
        np.testing.assert_allclose(seat, np.stack([sc.stent.at_surgery[n] for n in names]))
        with pytest.raises(InputError, match=r"fiducial: got PLM9, expected PLM1 / PLM2"):
            sc.fiducial_points(["PLM9"])
        urdf = sc.arm.urdf
    finally:
        sc.close()
    assert not urdf.exists()


def test_without_an_error_model_the_scene_is_exact():
    with RobotScene(seed=4) as sc:
        assert sc.arm is None and sc.feed.fps == 60.0 and sc.tracker_rig is sc.rig
        assert sc.characterisation is None and sc.led_tolerance is None  # nothing to do
        assert sc.markers == sc.design_markers == sc.true_markers
        q = sc.world.joint_state().q
        d = np.linalg.norm(sc.world.link_pose("tip")[:3, 3] - RobotModel().forward(q)[:3, 3])
        assert d < 1e-6  # the same URDF (PyBullet and Pinocchio to ~50 nm)
        assert sc.stent is None
        seat, ct = sc.fiducial_points(sc.phantom.plan.fiducial_names)
        np.testing.assert_array_equal(seat, sc.phantom.plan.fiducial_points())
        np.testing.assert_array_equal(ct, seat)


def test_the_characterisation_switch_is_checked_first():
    with pytest.raises(InputError, match="characterise_markers: got yes, expected True or False"):
        RobotScene(seed=4, characterise_markers="yes")
