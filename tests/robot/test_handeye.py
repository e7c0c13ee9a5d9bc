"""Hand-eye (eye-to-hand) calibration: known answers on synthetic data, recovery in the PyBullet
scene from tracked images, and the refusals before any motion."""

import math

import numpy as np
import pytest

from planning import se3
from planning.errors import CalibrationError, InputError, ShapeError
from robot.handeye import calibrate_hand_eye, check_data, residuals, rotation_figures
from robot.model import RobotModel
from robot.sim.calibration import collect_hand_eye, handeye_configurations
from robot.sim.scene import RobotScene


def synthetic(n=15, seed=0, rot_noise=0.0, trans_noise=0.0, spread=0.3):
    rng = np.random.default_rng(seed)
    Z = se3.random_transform(rng, max_translation=0.5)  # T_base_cam
    X = se3.random_transform(rng, max_translation=0.1)  # T_flange_tool
    A, B = [], []
    for _ in range(n):
        Ta = se3.from_rotvec(
            rng.normal(size=3) * spread, rng.uniform(-0.1, 0.1, 3) + np.array([0.5, 0, 0.3])
        )
        Tb = se3.invert(Z) @ Ta @ X
        Tb = Tb @ se3.from_rotvec(rng.normal(size=3) * rot_noise, rng.normal(size=3) * trans_noise)
        A.append(Ta)
        B.append(Tb)
    return np.array(A), np.array(B), Z, X


@pytest.mark.parametrize("method", ["park", "horaud", "tsai", "shah", "li"])
def test_exact_data_gives_the_exact_answer(method):
    A, B, Z, X = synthetic()
    res = calibrate_hand_eye(A, B, method=method, refine=False)
    assert np.allclose(res.T_base_cam, Z, atol=1e-6)
    assert np.allclose(res.T_flange_tool, X, atol=1e-6)
    assert res.translation_rms < 1e-6 and res.rotation_rms < 1e-6
    rot, trans = residuals(A, B, res.T_base_cam, res.T_flange_tool)
    assert rot.max() < 1e-6 and trans.max() < 1e-6


def test_refinement_reduces_the_error_under_noise():
    A, B, Z, X = synthetic(n=20, seed=3, rot_noise=1e-3, trans_noise=1e-4)
    raw = calibrate_hand_eye(A, B, refine=False)
    ref = calibrate_hand_eye(A, B, refine=True)
    err = [np.linalg.norm(r.T_base_cam[:3, 3] - Z[:3, 3]) for r in (raw, ref)]
    assert err[1] < err[0] and err[1] < 1e-3
    assert se3.rotation_distance(ref.T_flange_tool, X) < math.radians(0.1)
    assert ref.refined and not raw.refined


def test_hand_eye_from_tracked_images_recovers_camera_and_marker():
    """The scripted poses in PyBullet, the camera rendering the tool marker (0.1 px centroid
    noise), the real tracker: T_base_cam within 0.5 mm / 0.2°, T_flange_tool too."""
    model = RobotModel()
    with RobotScene(seed=11) as scene:
        configs = handeye_configurations(model, scene.world.layout.q_ready, n=12)
        data = collect_hand_eye(scene, model, configs, frames=6)
        res = calibrate_hand_eye(
            data.T_base_flange, data.T_cam_tool, marker_points=scene.markers["tool"].leds
        )
        assert res.n_poses >= 11
        assert np.linalg.norm(res.T_base_cam[:3, 3] - scene.T_base_cam[:3, 3]) < 0.5e-3
        assert se3.rotation_distance(res.T_base_cam, scene.T_base_cam) < math.radians(0.2)
        assert np.linalg.norm(res.T_flange_tool[:3, 3] - scene.T_flange_tool[:3, 3]) < 0.5e-3
        assert se3.rotation_distance(res.T_flange_tool, scene.T_flange_tool) < math.radians(0.2)
        assert res.rotation_spread > math.radians(15)
        assert res.translation_rms < 0.5e-3


def test_too_little_rotation_is_refused_naming_the_spread():
    A, B, _, _ = synthetic(spread=0.005)
    with pytest.raises(
        CalibrationError, match=r"hand-eye rotation spread: got 0\.\d+°, expected ≥ 10"
    ):
        calibrate_hand_eye(A, B)


def test_rotations_about_one_axis_are_refused():
    A, B, Z, X = synthetic()
    axis = np.array([0.0, 0.0, 1.0])
    A = np.array([
        se3.from_rotvec(axis * a, (0.5 + 0.01 * k, 0.0, 0.3))
        for k, a in enumerate(np.linspace(-0.4, 0.4, 12))
    ])  # fmt: skip
    B = np.array([se3.invert(Z) @ a @ X for a in A])
    with pytest.raises(CalibrationError, match="rotation axis spread"):
        calibrate_hand_eye(A, B)


def test_bad_inputs():
    A, B, _, _ = synthetic()
    with pytest.raises(CalibrationError, match="hand-eye poses: got 5"):
        calibrate_hand_eye(A[:5], B[:5])
    with pytest.raises(ShapeError, match="T_cam_tool"):
        check_data(A, B[:-1])
    with pytest.raises(InputError, match="method"):
        calibrate_hand_eye(A, B, method="magic")
    bad = B.copy()
    bad[3, :3, :3] *= 1.1
    with pytest.raises(InputError, match=r"T_cam_tool\[3\]"):
        calibrate_hand_eye(A, bad)
    # a slipped marker: poses inconsistent with any X, Z
    B2 = B.copy()
    B2[::2, :3, 3] += 0.01
    with pytest.raises(CalibrationError, match="hand-eye residuals"):
        calibrate_hand_eye(A, B2)


def test_rotation_figures():
    R = np.array([se3.from_rotvec((0.0, 0.0, a))[:3, :3] for a in (-0.2, 0.0, 0.2)])
    spread, axis_spread = rotation_figures(R)
    assert spread == pytest.approx(0.2, abs=1e-9)
    assert axis_spread == pytest.approx(0.0, abs=1e-9)
