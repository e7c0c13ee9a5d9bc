"""Digitization (paper eq. 2): known points, jitter, window rules and every refusal."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from navigation.calibration.digitize import Digitizer, digitize, summarize, tip_in_patient
from navigation.markers.pose import MarkerPose, MarkerStatus
from planning import se3
from planning.errors import DigitizationError, InputError, ShapeError, TransformError

P_DTIP = np.array([0.0, -0.12, -0.01])  # digitizer tip in its marker frame [m]


def scene(rng, point_patient):
    """A patient pose and a digitizer pose whose tip is on ``point_patient``."""
    T_cam_patient = se3.random_transform(rng, max_translation=0.05) @ se3.make_transform(
        None, [0, 0, 0.5]
    )
    R = se3.random_transform(rng)[:3, :3]
    q_cam = se3.apply(T_cam_patient, point_patient)
    T_cam_digitizer = se3.make_transform(R, q_cam - R @ P_DTIP)
    return T_cam_patient, T_cam_digitizer


def jitter(T, rng, rot=2e-4, trans=5e-5):
    """A pose perturbed by small rotation [rad] / translation [m] noise (tracking jitter)."""
    return se3.from_rotvec(rng.normal(scale=rot, size=3), rng.normal(scale=trans, size=3)) @ T


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_eq2_known_point_and_camera_invariance(seed):
    rng = np.random.default_rng(seed)
    point = rng.uniform(-0.04, 0.04, 3)
    Tp, Td = scene(rng, point)
    np.testing.assert_allclose(tip_in_patient(Tp, Td, P_DTIP), point, atol=1e-12)
    W = se3.random_transform(rng)  # moving the camera moves both poses alike
    np.testing.assert_allclose(tip_in_patient(W @ Tp, W @ Td, P_DTIP), point, atol=1e-12)


def test_window_mean_and_jitter():
    rng = np.random.default_rng(1)
    point = np.array([0.01, -0.02, 0.03])
    Tp, Td = scene(rng, point)
    dig = Digitizer(P_DTIP, window=12)
    frames = []
    for k in range(15):
        a, b = jitter(Tp, rng), jitter(Td, rng)
        frames.append((a, b))
        dig.add_matrices(a, b, timestamp=k / 48)
    res = dig.result()
    pts = np.array([tip_in_patient(a, b, P_DTIP) for a, b in frames[-12:]])  # last window only
    np.testing.assert_allclose(res.points, pts, atol=1e-15)
    np.testing.assert_allclose(res.point, pts.mean(axis=0), atol=1e-15)
    d = np.linalg.norm(pts - pts.mean(axis=0), axis=1)
    assert res.jitter_rms == pytest.approx(np.sqrt(np.mean(d**2)))
    assert res.jitter_max == pytest.approx(d.max())
    assert res.n_frames == 12 and res.timestamp == pytest.approx(14 / 48)
    assert np.linalg.norm(res.point - point) < 0.1e-3  # averaging beats the per-frame noise
    assert 5e-6 < res.jitter_rms < res.jitter_max < 0.5e-3


def test_patient_moving_with_resting_digitizer_is_still():
    """The jaw moves 5 mm during the window with the digitizer resting on the fiducial."""
    rng = np.random.default_rng(2)
    point = np.array([0.0, 0.01, 0.02])
    Tp, Td = scene(rng, point)
    dig = Digitizer(P_DTIP)
    for k in range(10):
        M = se3.from_rotvec([0, 0.01 * k, 0], [0.0005 * k, 0, 0])
        dig.add(
            MarkerPose.from_matrix("T", M @ Tp, k * 0.02),
            MarkerPose.from_matrix("L", M @ Td, k * 0.02),
        )
    res = dig.result()
    np.testing.assert_allclose(res.point, point, atol=1e-12)
    assert res.jitter_max < 1e-12


def test_digitizer_sliding_is_refused():
    rng = np.random.default_rng(3)
    Tp, Td = scene(rng, np.zeros(3))
    dig = Digitizer(P_DTIP, max_motion=0.5e-3)
    for k in range(10):  # the tip slides 0.25 mm per frame
        dig.add_matrices(Tp, se3.make_transform(None, [0.00025 * k, 0, 0]) @ Td, k * 0.02)
    with pytest.raises(
        DigitizationError,
        match=r"digitizer motion: got 1\.\d+ mm from the window mean \(frame [09]\), expected ≤ 0\.500 mm",
    ):
        dig.result()
    loose = Digitizer(P_DTIP, max_motion=2e-3)
    for k in range(10):
        loose.add_matrices(Tp, se3.make_transform(None, [0.00025 * k, 0, 0]) @ Td, k * 0.02)
    assert loose.result().jitter_max == pytest.approx(1.125e-3)


def test_marker_not_ok_in_window():
    rng = np.random.default_rng(4)
    Tp, Td = scene(rng, np.zeros(3))
    dig = Digitizer(P_DTIP, window=5)
    for k in range(5):
        pat = MarkerPose.missing("T", k) if k == 2 else MarkerPose.from_matrix("T", Tp, k)
        dig.add(pat, MarkerPose.from_matrix("L", Td, k))
    with pytest.raises(
        DigitizationError, match=r"patient marker 'T' in window frame 2: got missing, expected ok"
    ):
        dig.result()
    for k in range(2):  # the bad frame is still in the window
        dig.add(MarkerPose.from_matrix("T", Tp, 5 + k), MarkerPose.from_matrix("L", Td, 5 + k))
        with pytest.raises(DigitizationError, match=rf"window frame {1 - k}: got missing"):
            dig.result()
    dig.add(MarkerPose.from_matrix("T", Tp, 7), MarkerPose.from_matrix("L", Td, 7))  # slid out
    assert dig.result().n_frames == 5
    partial = MarkerPose("L", MarkerStatus.PARTIAL, Td, 1e-4, (0, 1, 2), 11.0)
    dig.add(MarkerPose.from_matrix("T", Tp, 11.0), partial)
    with pytest.raises(
        DigitizationError, match=r"digitizer marker 'L' in window frame 4: got partial, expected ok"
    ):
        dig.result()
    lenient = Digitizer(P_DTIP, window=1, accepted=(MarkerStatus.OK, MarkerStatus.PARTIAL))
    lenient.add(MarkerPose.from_matrix("T", Tp, 11.0), partial)
    assert lenient.result().n_frames == 1
    mono = MarkerPose("L", MarkerStatus.MONOCULAR, Td, 1e-4, (0, 1, 2, 3, 4), 12.0)
    lenient.add(MarkerPose.from_matrix("T", Tp, 12.0), mono)
    with pytest.raises(DigitizationError, match="got monocular, expected ok or partial"):
        lenient.result()


def test_window_not_full_skew_and_reset():
    rng = np.random.default_rng(5)
    Tp, Td = scene(rng, np.zeros(3))
    dig = Digitizer(P_DTIP, window=4)
    for k in range(3):
        dig.add_matrices(Tp, Td, k)
    assert not dig.ready
    with pytest.raises(DigitizationError, match="window: got 3 frames, expected 4 frames"):
        dig.result()
    dig.add(MarkerPose.from_matrix("T", Tp, 3.0), MarkerPose.from_matrix("L", Td, 3.01))
    with pytest.raises(DigitizationError, match=r"window frame 3 timestamps: got 10\.00 ms apart"):
        dig.result()
    dig.reset()
    assert dig.n_frames == 0


def test_arrays_api_and_bad_input():
    rng = np.random.default_rng(6)
    point = np.array([0.02, 0.0, -0.01])
    Tp, Td = scene(rng, point)
    Tps = np.stack([jitter(Tp, rng) for _ in range(8)])
    Tds = np.stack([jitter(Td, rng) for _ in range(8)])
    res = digitize(Tps, Tds, P_DTIP)
    assert res.n_frames == 8 and np.linalg.norm(res.point - point) < 0.2e-3
    assert digitize(Tp, Td, P_DTIP).jitter_max == 0.0
    with pytest.raises(ShapeError, match="T_cam_digitizer: got 7 poses, expected 8 poses"):
        digitize(Tps, Tds[:7], P_DTIP)
    with pytest.raises(ShapeError, match=r"T_cam_patient: got shape \(8, 3, 4\)"):
        digitize(Tps[:, :3], Tds, P_DTIP)
    bad = Tds.copy()
    bad[4, 0, 0] = np.nan
    with pytest.raises(TransformError, match=r"T_cam_digitizer\[4\]"):
        digitize(Tps, bad, P_DTIP)
    with pytest.raises(TransformError, match="T_cam_patient: got max"):
        tip_in_patient(Tp @ np.diag([1.1, 1, 1, 1]), Td, P_DTIP)
    with pytest.raises(ShapeError, match="p_dtip"):
        tip_in_patient(Tp, Td, [0.0, 0.1])
    with pytest.raises(DigitizationError, match="motion"):
        summarize(np.array([[0, 0, 0], [0.002, 0, 0]]), 0.5e-3)
    dig = Digitizer(P_DTIP)
    with pytest.raises(InputError, match="digitizer: got ndarray, expected a MarkerPose"):
        dig.add(MarkerPose.from_matrix("T", Tp), Td)
    with pytest.raises(InputError, match="window: got 0"):
        Digitizer(P_DTIP, window=0)
    with pytest.raises(InputError, match="max_motion"):
        Digitizer(P_DTIP, max_motion=0.0)
    with pytest.raises(InputError, match=r"accepted: got \['bogus'\], expected ok / partial"):
        Digitizer(P_DTIP, accepted=("bogus",))
