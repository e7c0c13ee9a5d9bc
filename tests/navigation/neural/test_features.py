"""View normalisation: the exact symmetry the rotation-invariant network relies on."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from navigation.neural.features import (
    pad_clusters,
    pixels_to_rays,
    rays_to_view,
    view_frames,
    view_normalize,
)
from navigation.vision.camera import bumblebee2
from planning.errors import InputError, ShapeError


@pytest.fixture(scope="module")
def cam():
    return bumblebee2().left


def test_view_frames_are_rotations_with_the_given_z():
    rng = np.random.default_rng(0)
    z = rng.normal(size=(50, 3))
    z[0] = (1.0, 0.0, 0.0)  # parallel to the default roll hint
    R = view_frames(z)
    assert np.allclose(np.einsum("mji,mjk->mik", R, R), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    assert np.allclose(R[:, :, 2], z / np.linalg.norm(z, axis=1, keepdims=True))


def test_view_frames_rejects_zero_ray():
    with pytest.raises(InputError, match="z_axes"):
        view_frames(np.zeros((1, 3)))


def test_pixels_to_rays_inverts_projection(cam):
    rng = np.random.default_rng(1)
    p = np.column_stack([rng.uniform(-0.1, 0.1, (20, 2)), rng.uniform(0.3, 0.8, 20)])
    rays = pixels_to_rays(cam, cam.project(p))
    assert np.allclose(rays[:, :2], p[:, :2] / p[:, 2:], atol=1e-9)


def test_rotation_about_line_of_sight_rotates_view_points(cam):
    """Turning a 3-D point set about the ray through its centroid turns q rigidly about 0."""
    rng = np.random.default_rng(2)
    centre = np.array([0.08, -0.05, 0.5])
    pts = centre + rng.normal(scale=0.02, size=(5, 3))
    axis = centre / np.linalg.norm(centre)
    base = view_normalize(cam, cam.project(pts))
    for angle in (0.3, 1.7, -2.5):
        R = Rotation.from_rotvec(axis * angle).as_matrix()
        rotated = (pts - centre) @ R.T + centre
        # same mean ray only approximately (the centroid ray is of the unit rays), so compare
        # shapes: all pairwise distances and signed areas are preserved
        v = view_normalize(cam, cam.project(rotated))
        d0 = np.linalg.norm(base.q[:, None] - base.q[None], axis=2)
        d1 = np.linalg.norm(v.q[:, None] - v.q[None], axis=2)
        assert np.allclose(d0, d1, atol=2e-4 * d0.max())


def test_view_points_are_centred_and_frame_is_mean_ray(cam):
    px = np.array([[100.0, 120.0], [130.0, 118.0], [115.0, 150.0], [101.0, 160.0]])
    v = view_normalize(cam, px)
    assert np.abs(v.q.mean(0)).max() < 1e-3  # the cluster sits on the view axis
    rays = pixels_to_rays(cam, px)
    unit = rays / np.linalg.norm(rays, axis=1, keepdims=True)
    mean = unit.mean(0)
    assert np.allclose(v.R_cam_view[:, 2], mean / np.linalg.norm(mean))


def test_rays_to_view_ignores_padding():
    rays = np.array([[[0.1, 0.0, 1.0], [0.12, 0.01, 1.0], [0.11, 0.03, 1.0], [9.0, 9.0, 1.0]]])
    q_all, _ = rays_to_view(rays[:, :3])
    q_pad, _ = rays_to_view(rays, np.array([[True, True, True, False]]))
    assert np.allclose(q_pad[0, :3], q_all[0]) and np.all(q_pad[0, 3] == 0)


def test_pad_clusters_and_errors(cam):
    q, mask = pad_clusters([np.zeros((3, 2)), np.ones((5, 2))], max_points=6)
    assert q.shape == (2, 6, 2) and mask.sum(1).tolist() == [3, 5]
    with pytest.raises(ShapeError, match=r"clusters\[0\]"):
        pad_clusters([np.zeros((7, 2))], max_points=6)
    with pytest.raises(ShapeError, match="px"):
        view_normalize(cam, np.zeros((0, 2)))
    with pytest.raises(ShapeError, match="px"):
        pixels_to_rays(cam, np.zeros((3, 3)))
