"""The default rest layout: the site in front of the rig, the drill 45° down, the markers
facing the camera (navigation.sim.layout)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from navigation.sim import world as world_module
from navigation.sim.layout import (
    DIGITIZER_MARKER_IN_TIP,
    ENTRY_CAM,
    TOOL_MARKER_IN_TIP,
    axis_cam,
    jaw_rest_pose,
    patient_rest_pose,
    tip_marker_design,
    working_R_cam_tip,
)
from planning import se3
from planning.phantom import make_phantom


def test_layout_puts_the_site_in_front_of_the_rig():
    implant = make_phantom().plan.implant()
    T_cam_jaw0 = jaw_rest_pose(implant)
    entry_cam = se3.apply(T_cam_jaw0, implant.entry)
    np.testing.assert_allclose(entry_cam, ENTRY_CAM, atol=1e-12)
    assert 0.5 < entry_cam[2] < 0.6
    axis = T_cam_jaw0[:3, :3] @ implant.axis
    np.testing.assert_allclose(axis, axis_cam(), atol=1e-12)
    assert math.degrees(se3.angle_between(axis, (0, 0, 1))) == pytest.approx(45.0, abs=1e-6)


@pytest.mark.parametrize("marker_in_tip", [TOOL_MARKER_IN_TIP, DIGITIZER_MARKER_IN_TIP])
def test_the_markers_face_the_camera_at_rest(marker_in_tip):
    T_cam_tip = se3.make_transform(working_R_cam_tip(axis_cam()), ENTRY_CAM)
    for T in (T_cam_tip @ se3.invert(tip_marker_design(marker_in_tip)), patient_rest_pose()):
        to_cam = -T[:3, 3] / np.linalg.norm(T[:3, 3])
        assert se3.angle_between(T[:3, 2], to_cam) < 1e-9


def test_the_world_still_exports_the_layout():
    assert world_module.ENTRY_CAM is ENTRY_CAM
    assert world_module.DIVOT_OFFSET_CAM is not None
