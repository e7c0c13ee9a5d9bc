import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planning import se3
from planning.errors import ShapeError, TransformError


def _rand(seed: int) -> np.ndarray:
    return se3.random_transform(np.random.default_rng(seed), max_translation=0.5)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_inverse_is_identity(seed):
    T = _rand(seed)
    np.testing.assert_allclose(se3.compose(T, se3.invert(T)), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(se3.invert(se3.invert(T)), T, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(0, 2**31 - 1))
def test_compose_matches_apply(s1, s2):
    A, B = _rand(s1), _rand(s2)
    p = np.random.default_rng(s1 ^ s2).normal(size=(5, 3))
    np.testing.assert_allclose(
        se3.apply(se3.compose(A, B), p), se3.apply(A, se3.apply(B, p)), atol=1e-12
    )


def test_validate_accepts_rigid_and_returns_float():
    T = _rand(3)
    out = se3.validate_transform(T.astype(np.float32).astype(np.float64), "T_cam_tool", tol=1e-6)
    assert out.dtype == np.float64


@pytest.mark.parametrize(
    ("mutate", "pattern"),
    [
        (lambda T: T[:3, :3] * 1.01, r"T_x: .*orthonormal"),
        (lambda T: np.where(np.eye(4, dtype=bool), np.nan, T), r"T_x: .*finite"),
        (lambda T: np.vstack([T[:3], [1, 0, 0, 1]]), r"T_x\[3\].*\[0, 0, 0, 1\]"),
        (lambda T: T @ np.diag([1, 1, -1, 1]), r"T_x: .*det"),
        (lambda T: T[:3], r"T_x: .*shape 4×4"),
    ],
)
def test_validate_rejects(mutate, pattern):
    T = _rand(1)
    bad = mutate(T)
    if bad.shape == (3, 3):
        bad = np.block([[bad, T[:3, 3:]], [np.zeros((1, 3)), np.ones((1, 1))]])
    with pytest.raises(TransformError, match=pattern):
        se3.validate_transform(bad, "T_x")


def test_as_array_shape_error_names_field():
    with pytest.raises(ShapeError, match=r"points: got shape \(4, 2\), expected shape N×3"):
        se3.as_array(np.zeros((4, 2)), (None, 3), "points")


def test_orthonormalize_and_angles():
    rng = np.random.default_rng(0)
    R = se3.random_transform(rng)[:3, :3]
    noisy = R + 1e-3 * rng.normal(size=(3, 3))
    Rn = se3.orthonormalize(noisy)
    np.testing.assert_allclose(Rn.T @ Rn, np.eye(3), atol=1e-12)
    assert np.linalg.det(Rn) == pytest.approx(1.0)
    T = se3.from_rotvec([0, 0, 0.3])
    assert se3.rotation_angle(T) == pytest.approx(0.3)
    assert se3.rotation_distance(T, np.eye(4)) == pytest.approx(0.3)
    assert se3.angle_between([1, 0, 0], [0, 1, 0]) == pytest.approx(np.pi / 2)
    assert se3.angle_between([1, 0, 0], [1, 1e-9, 0]) == pytest.approx(1e-9)


def test_frame_from_z_deterministic_roll():
    z = np.array([0.1, -0.2, 1.0])
    T = se3.frame_from_z(z, origin=[1, 2, 3])
    np.testing.assert_allclose(T[:3, 2], z / np.linalg.norm(z))
    assert T[:3, 0] @ [0, 1, 0] == pytest.approx(T[:3, 0][1])
    se3.validate_transform(T)
    T2 = se3.frame_from_z([1, 0, 0])  # hint parallel to z: falls back
    se3.validate_transform(T2)
    with pytest.raises(TransformError, match="z_axis"):
        se3.frame_from_z([0, 0, 0])


def test_mm_roundtrip():
    T = _rand(7)
    np.testing.assert_allclose(se3.from_mm(se3.to_mm(T)), T)
    assert se3.to_mm(T)[0, 3] == pytest.approx(T[0, 3] * 1000)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_exp_log_so3_match_scipy_and_invert(seed):
    from scipy.spatial.transform import Rotation

    v = np.random.default_rng(seed).normal(size=3)
    v *= np.random.default_rng(seed + 1).uniform(0, 3.1) / np.linalg.norm(v)
    np.testing.assert_allclose(se3.exp_so3(v), Rotation.from_rotvec(v).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(se3.log_so3(se3.exp_so3(v)), v, atol=1e-9)
    np.testing.assert_allclose(se3.exp_so3(np.zeros(3)), np.eye(3))


def test_mean_transform_of_nearby_poses():
    """Rotations ±0.01 rad about one axis and translations ±1 mm average back to the middle."""
    T0 = se3.make_transform(se3.from_rotvec([0.2, -0.1, 0.4])[:3, :3], (0.1, 0.2, 0.3))
    Ts = []
    for d in (-1.0, 0.0, 1.0):
        T = T0 @ se3.from_rotvec([0.0, 0.0, 0.01 * d])
        T[:3, 3] += (1e-3 * d, 0.0, 0.0)
        Ts.append(T)
    M = se3.mean_transform(Ts)
    np.testing.assert_allclose(M, T0, atol=1e-12)
    np.testing.assert_allclose(M[:3, :3].T @ M[:3, :3], np.eye(3), atol=1e-12)
