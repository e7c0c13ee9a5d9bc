"""The transform chain (paper eq. 1): round trips, invariances and validation."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from navigation.guidance.chain import TransformChain, tip_in_path
from planning import se3
from planning.errors import TransformError


def setup(rng):
    """Random fixed transforms and a patient pose; the tool pose that puts the tip at
    ``T_path_tip`` is derived by inverting eq. 1."""
    T_ct_path = se3.random_transform(rng, max_translation=0.05)
    T_ct_patient = se3.random_transform(rng, max_translation=0.1)
    T_tool_tip = se3.random_transform(rng, max_translation=0.12)
    T_cam_patient = se3.random_transform(rng, max_translation=0.1) @ se3.make_transform(
        None, [0, 0, 0.5]
    )
    return T_ct_path, T_ct_patient, T_tool_tip, T_cam_patient


def tool_for(T_path_tip, T_ct_path, T_ct_patient, T_tool_tip, T_cam_patient):
    return (
        T_cam_patient @ se3.invert(T_ct_patient) @ T_ct_path @ T_path_tip @ se3.invert(T_tool_tip)
    )


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_round_trip_and_explicit_product(seed):
    rng = np.random.default_rng(seed)
    fixed = setup(rng)
    T_ct_path, T_ct_patient, T_tool_tip, T_cam_patient = fixed
    want = se3.random_transform(rng, max_translation=0.02)
    T_cam_tool = tool_for(want, *fixed)
    got = tip_in_path(T_ct_path, T_ct_patient, T_cam_patient, T_cam_tool, T_tool_tip)
    np.testing.assert_allclose(got, want, atol=1e-12)
    inv = np.linalg.inv
    explicit = inv(T_ct_path) @ T_ct_patient @ inv(T_cam_patient) @ T_cam_tool @ T_tool_tip
    np.testing.assert_allclose(got, explicit, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_invariant_under_a_common_camera_motion(seed):
    """Moving the camera (or the whole scene) changes both marker poses alike, not the tip."""
    rng = np.random.default_rng(seed)
    T_ct_path, T_ct_patient, T_tool_tip, T_cam_patient = setup(rng)
    chain = TransformChain(T_ct_path, T_ct_patient, T_tool_tip)
    T_cam_tool = se3.random_transform(rng, max_translation=0.3)
    W = se3.random_transform(rng, max_translation=1.0)
    np.testing.assert_allclose(
        chain.T_path_tip(W @ T_cam_patient, W @ T_cam_tool),
        chain.T_path_tip(T_cam_patient, T_cam_tool),
        atol=1e-12,
    )


def test_path_in_camera_is_consistent():
    rng = np.random.default_rng(3)
    T_ct_path, T_ct_patient, T_tool_tip, T_cam_patient = setup(rng)
    chain = TransformChain(T_ct_path, T_ct_patient, T_tool_tip)
    T_cam_tool = se3.random_transform(rng)
    T_cam_path = chain.T_cam_path(T_cam_patient)
    np.testing.assert_allclose(
        se3.invert(T_cam_path) @ T_cam_tool @ T_tool_tip,
        chain.T_path_tip(T_cam_patient, T_cam_tool),
        atol=1e-12,
    )
    np.testing.assert_allclose(
        chain.T_path_patient, se3.invert(T_ct_path) @ T_ct_patient, atol=1e-15
    )


@pytest.mark.parametrize("which", ["T_ct_path", "T_ct_patient", "T_tool_tip"])
def test_fixed_inputs_validated(which):
    args = dict(
        zip(["T_ct_path", "T_ct_patient", "T_tool_tip"], setup(np.random.default_rng(0))[:3])
    )
    bad = dict(args)
    bad[which] = args[which] @ np.diag([1.0, 1.02, 1.0, 1.0])
    with pytest.raises(TransformError, match=rf"{which}: got max\|RᵀR−I\|"):
        TransformChain(**bad)
    bad[which] = np.full((4, 4), np.nan)
    with pytest.raises(TransformError, match=rf"{which}: .*finite"):
        TransformChain(**bad)
    bad[which] = np.eye(3)
    with pytest.raises(TransformError, match=rf"{which}: got shape \(3, 3\)"):
        TransformChain(**bad)


def test_tracked_inputs_validated():
    T_ct_path, T_ct_patient, T_tool_tip, T_cam_patient = setup(np.random.default_rng(1))
    chain = TransformChain(T_ct_path, T_ct_patient, T_tool_tip)
    mirrored = T_cam_patient @ np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(TransformError, match=r"T_cam_patient: got det\(R\) = −1"):
        chain.T_path_tip(mirrored, np.eye(4))
    nan = np.eye(4)
    nan[0, 3] = np.nan
    with pytest.raises(TransformError, match="T_cam_tool"):
        chain.T_path_tip(T_cam_patient, nan)
    with pytest.raises(TransformError, match="T_cam_patient"):
        chain.T_cam_path(np.zeros((4, 4)))
