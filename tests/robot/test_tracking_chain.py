"""The calibrated chain: the camera from a tool frame, the axis in base, the online camera
estimate, a new registration and a re-registered camera (robot.tracking_chain)."""

from __future__ import annotations

import numpy as np

from planning import se3
from robot.tracked_axis import ChainCalibration as ExportedCalibration
from robot.tracking_chain import ChainCalibration, TrackingChain


def _T(rv, p):
    return se3.make_transform(se3.from_rotvec(np.asarray(rv, float))[:3, :3], p)


T_FT = _T([0.1, 0.0, 0.2], (0.0, 0.01, 0.1))
T_BC = _T([0.0, 0.3, 0.0], (0.5, -0.2, 0.8))
T_CP = _T([0.2, 0.1, 0.0], (0.01, 0.02, 0.03))
T_CPATH = _T([0.0, 0.0, 0.4], (0.02, 0.0, 0.01))
CAL = ChainCalibration(T_FT, T_BC, T_CP, T_CPATH)


def test_a_tool_frame_gives_back_the_camera_and_the_axis_follows_eq1():
    ch = TrackingChain(CAL)
    T_base_flange = _T([0.0, 0.2, 0.1], (0.3, 0.1, 0.4))
    T_cam_tool = se3.invert(T_BC) @ T_base_flange @ T_FT  # what the camera sees
    np.testing.assert_allclose(ch.camera_from_tool(T_base_flange, T_cam_tool), T_BC, atol=1e-12)
    for k in range(3):
        ch.on_tool(T_base_flange, T_cam_tool, 0.1 * k, 0.1)
    np.testing.assert_allclose(ch.T_base_cam, T_BC, atol=1e-9)
    T_cam_patient = _T([0.0, 0.1, 0.0], (0.0, 0.0, 0.6))
    expected = T_BC @ T_cam_patient @ se3.invert(T_CP) @ T_CPATH
    np.testing.assert_allclose(ch.T_base_path(T_cam_patient), expected, atol=1e-9)


def test_offline_the_hand_eye_camera_is_kept():
    ch = TrackingChain(CAL, online=False)
    ch.on_tool(np.eye(4), _T([0.0, 0.0, 0.5], (1.0, 0.0, 0.0)), 0.0, 0.1)
    np.testing.assert_array_equal(ch.T_base_cam, CAL.validated().T_base_cam)


def test_a_new_registration_and_a_re_registered_camera():
    ch = TrackingChain(CAL)
    T_new = _T([0.0, 0.0, 0.1], (0.0, 0.0, 0.01))
    ch.set_registration(T_new)
    np.testing.assert_allclose(ch.T_patient_path, se3.invert(T_new) @ T_CPATH, atol=1e-12)
    T_bumped = _T([0.0, 0.31, 0.0], (0.5, -0.2, 0.8))
    ch.restart_camera(T_bumped)
    np.testing.assert_allclose(ch.T_base_cam, T_bumped, atol=1e-12)
    np.testing.assert_array_equal(ch.calib.T_base_cam, T_bumped)
    assert ExportedCalibration is ChainCalibration
