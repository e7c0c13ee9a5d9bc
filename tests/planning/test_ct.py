import numpy as np
import pytest

from planning.ct import CTVolume
from planning.errors import InputError, ShapeError, UnitsError
from planning.plan import Implant
from planning.se3 import random_transform

MM = 1e-3
COEF = np.array([2.0e4, -1.0e4, 3.0e4])  # HU per metre of a linear ramp in ct


def ramp_volume(T=None, shape=(30, 40, 50), spacing=(0.5 * MM, 0.6 * MM, 0.8 * MM)):
    """A volume whose HU is a linear function of the ct position (trilinear sampling is exact)."""
    T = np.eye(4) if T is None else T
    vol = CTVolume.from_array(np.zeros(shape), spacing, T[:3, 3], T[:3, :3])
    nk, nj, ni = shape
    k, j, i = np.meshgrid(np.arange(nk), np.arange(nj), np.arange(ni), indexing="ij")
    p = vol.voxel_to_ct(np.stack([i, j, k], -1).reshape(-1, 3).astype(float))
    hu = (p @ COEF + 100.0).reshape(shape)
    return CTVolume(hu, vol.A_ct_voxel)


def test_geometry_and_inverse():
    T = random_transform(np.random.default_rng(1), 1.0, 0.05)
    vol = ramp_volume(T)
    assert vol.dims == (50, 40, 30)
    np.testing.assert_allclose(vol.spacing, [0.5 * MM, 0.6 * MM, 0.8 * MM])
    np.testing.assert_allclose(vol.directions, T[:3, :3], atol=1e-12)
    np.testing.assert_allclose(vol.origin, T[:3, 3])
    ijk = np.random.default_rng(2).uniform(0, 29, (20, 3))
    np.testing.assert_allclose(vol.ct_to_voxel(vol.voxel_to_ct(ijk)), ijk, atol=1e-9)
    np.testing.assert_allclose(vol.voxel_to_ct([1, 0, 0]) - vol.origin, T[:3, 0] * 0.5 * MM)
    assert vol.contains(vol.center) and not vol.contains(vol.voxel_to_ct([-1, 0, 0]))


def test_sample_exact_on_ramp_and_outside():
    vol = ramp_volume(random_transform(np.random.default_rng(3), 1.0, 0.05))
    ijk = np.random.default_rng(4).uniform(1, 28, (50, 3))
    p = vol.voxel_to_ct(ijk)
    np.testing.assert_allclose(vol.sample(p), p @ COEF + 100.0, rtol=1e-5, atol=0.05)
    assert vol.sample(vol.voxel_to_ct([-5, 0, 0])) == pytest.approx(-1000.0)
    assert vol.sample(vol.voxel_to_ct([-5, 0, 0]), cval=-2.0) == pytest.approx(-2.0)


def test_standard_planes_orientation():
    vol = ramp_volume()
    c = vol.center
    ax = vol.axial(c, width=10 * MM, height=8 * MM, pixel_size=0.25 * MM)
    assert ax.shape == (32, 40)
    R = ax.T_ct_plane[:3, :3]
    np.testing.assert_allclose(R, np.eye(3), atol=1e-12)  # u → +x, v → +y, normal +z
    co = vol.coronal(c, width=10 * MM, height=8 * MM)
    np.testing.assert_allclose(co.T_ct_plane[:3, :3] @ [0, 1, 0], [0, 0, -1], atol=1e-12)
    sa = vol.sagittal(c, width=10 * MM, height=8 * MM)
    np.testing.assert_allclose(sa.T_ct_plane[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    for s in (ax, co, sa):
        # the point lies in each plane, at the image centre
        uv, d = s.ct_to_pixel(c)
        assert abs(d) < 1e-12
        np.testing.assert_allclose(uv, (np.array(s.shape[::-1]) - 1) / 2, atol=1e-9)
        # pixel values are the ramp at the pixel's ct position
        H, W = s.shape
        uv = np.stack(np.meshgrid(np.arange(W), np.arange(H)), -1).reshape(-1, 2)
        np.testing.assert_allclose(
            s.image.reshape(-1), s.pixel_to_ct(uv) @ COEF + 100.0, rtol=1e-5, atol=0.05
        )


def test_oblique_slices_along_and_across_the_axis():
    vol = ramp_volume(
        random_transform(np.random.default_rng(5), 0.6, 0.0),
        shape=(60, 60, 60),
        spacing=(0.5 * MM,) * 3,
    )
    c = vol.center
    imp = Implant.from_axis(36, c - [0, 0, 0.006], [0.3, -0.2, -1.0], 10 * MM, 4 * MM)
    T = imp.T_ct_path
    s = vol.along_axis(
        T, angle=0.4, width=12 * MM, before=3 * MM, after=12 * MM, pixel_size=0.25 * MM
    )
    assert s.shape == (60, 48)
    uv_e, d_e = s.ct_to_pixel(imp.entry)
    uv_a, d_a = s.ct_to_pixel(imp.apex)
    assert abs(d_e) < 1e-12 and abs(d_a) < 1e-12
    assert uv_e[0] == pytest.approx(23.5) and uv_a[0] == pytest.approx(23.5)  # centre column
    assert uv_e[1] == pytest.approx(3 * MM / (0.25 * MM) - 0.5, abs=0.51)
    assert (uv_a[1] - uv_e[1]) * 0.25 * MM == pytest.approx(10 * MM)  # rows go down the axis
    H, W = s.shape
    uv = np.stack(np.meshgrid(np.arange(W), np.arange(H)), -1).reshape(-1, 2)
    p = s.pixel_to_ct(uv)
    inside = vol.contains(p)
    np.testing.assert_allclose(
        s.image.reshape(-1)[inside], p[inside] @ COEF + 100.0, rtol=1e-5, atol=0.05
    )
    x = vol.across_axis(T, depth=5 * MM, size=8 * MM, pixel_size=0.5 * MM)
    uv, d = x.ct_to_pixel(imp.point_at(5 * MM))
    assert abs(d) < 1e-12
    np.testing.assert_allclose(uv, [7.5, 7.5], atol=1e-9)
    np.testing.assert_allclose(x.T_ct_plane[:3, 2], imp.axis, atol=1e-12)


def test_volume_validation():
    with pytest.raises(ShapeError, match=r"hu: got shape \(4, 4\)"):
        CTVolume(np.zeros((4, 4)), np.eye(4))
    with pytest.raises(InputError, match=r"hu: got NaN/inf voxels"):
        CTVolume(np.full((2, 2, 2), np.nan), np.diag([1e-3, 1e-3, 1e-3, 1]))
    with pytest.raises(UnitsError, match=r"voxel spacing: .*look like millimetres"):
        CTVolume.from_array(np.zeros((2, 2, 2)), (0.5, 0.5, 0.5))
    with pytest.raises(InputError, match=r"A_ct_voxel: got non-orthogonal axes"):
        CTVolume.from_array(
            np.zeros((2, 2, 2)), (1e-3,) * 3, directions=[[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]
        )
    vol = ramp_volume()
    with pytest.raises(InputError, match=r"pixel_size: got 0\.5 m"):
        vol.axial(vol.center, pixel_size=0.5)
    with pytest.raises(InputError, match=r"width: got 40 m"):
        vol.axial(vol.center, width=40.0)


def test_affine_validation():
    A = np.diag([1e-3, 1e-3, 1e-3, 1.0])
    A[3, 0] = 1.0
    with pytest.raises(ShapeError, match=r"A_ct_voxel\[3\]: got .*expected \[0, 0, 0, 1\]"):
        CTVolume(np.zeros((2, 2, 2)), A)
    with pytest.raises(InputError, match=r"A_ct_voxel: got .*expected non-zero voxel spacing"):
        CTVolume(np.zeros((2, 2, 2)), np.diag([1e-3, 0, 1e-3, 1.0]))
