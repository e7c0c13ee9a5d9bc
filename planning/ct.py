"""A CT volume in CT coordinates and the planes a navigation display draws on.

``ct`` is the DICOM patient coordinate system (LPS: +x patient left, +y posterior,
+z superior) in **metres**.  A :class:`CTVolume` holds Hounsfield units indexed
``hu[k, j, i]`` (slice, row, column, as DICOM stacks them) and the affine
``A_ct_voxel`` that maps the voxel index ``(i, j, k, 1)`` to ``ct``.  It is an
affine, not a rigid transform: its columns are the direction cosines scaled by the
voxel spacing.  Voxel centres sit at integer indices.

Slices (:class:`Slice`) are sampled with trilinear interpolation
(``scipy.ndimage.map_coordinates``); each carries the rigid pose ``T_ct_plane`` of
its pixel grid, so pixel ``(u, v)`` (column, row) is the ct point
``T_ct_plane @ (u·px, v·px, 0)`` — what an overlay needs to draw the plan on it.
DICOM reading and writing are in :mod:`planning.dicom`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import map_coordinates

from planning.errors import InputError, ShapeError, UnitsError
from planning.se3 import Array, apply, as_array, invert, make_transform

MM = 1e-3
AIR_HU = -1000.0
#: Default width and height of a slice [m]; the default pixel pitch is the smallest voxel spacing.
DEFAULT_EXTENT = 40 * MM


@dataclass(frozen=True)
class Slice:
    """A planar resampling of a volume.

    Attributes
    ----------
    image: (H, W) float32 HU; row ``v`` down, column ``u`` right.
    T_ct_plane: pose of the pixel grid in ct [m]: x along columns (+u), y along rows
        (+v), z the plane normal; origin at the centre of pixel (0, 0).
    pixel_size: pixel pitch [m] (square pixels).
    """

    image: NDArray[np.float32]
    T_ct_plane: Array
    pixel_size: float

    @property
    def shape(self) -> tuple[int, int]:
        return self.image.shape  # type: ignore[return-value]

    def pixel_to_ct(self, uv: ArrayLike) -> Array:
        """ct points [m] of pixel coordinates ``uv`` (shape (2,) or (N, 2), column, row)."""
        uv = np.asarray(uv, dtype=np.float64)
        local = np.concatenate([uv * self.pixel_size, np.zeros((*uv.shape[:-1], 1))], axis=-1)
        return apply(self.T_ct_plane, local)

    def ct_to_pixel(self, p_ct: ArrayLike) -> tuple[Array, Array]:
        """Pixel coordinates ``(u, v)`` of ct points and their signed distance [m] to the
        plane (the projection along the normal)."""
        local = apply(invert(self.T_ct_plane), np.asarray(p_ct, dtype=np.float64))
        return local[..., :2] / self.pixel_size, local[..., 2]


@dataclass(frozen=True)
class CTVolume:
    """CT intensities with their voxel-to-ct affine.

    Attributes
    ----------
    hu: (nk, nj, ni) float32 Hounsfield units (slice, row, column).
    A_ct_voxel: 4×4 affine, ``p_ct = A_ct_voxel @ (i, j, k, 1)`` [m].
    series_uid: DICOM SeriesInstanceUID ("" when unknown).
    source: where it was read from ("" when built in memory).
    """

    hu: NDArray[np.float32]
    A_ct_voxel: Array
    series_uid: str = ""
    source: str = ""

    def __post_init__(self) -> None:
        hu = np.asarray(self.hu)
        if hu.ndim != 3 or min(hu.shape) < 1 or not np.issubdtype(hu.dtype, np.number):
            raise ShapeError(
                field="hu",
                value=f"shape {hu.shape}, dtype {hu.dtype}",
                expected="a 3-D numeric array (slices, rows, columns)",
            )
        hu = hu.astype(np.float32, copy=False)
        if not np.all(np.isfinite(hu)):
            raise InputError(field="hu", value="NaN/inf voxels", expected="finite HU values")
        A = as_array(self.A_ct_voxel, (4, 4), "A_ct_voxel")
        if not np.allclose(A[3], (0, 0, 0, 1)):
            raise ShapeError(field="A_ct_voxel[3]", value=A[3], expected="[0, 0, 0, 1]")
        spacing = np.linalg.norm(A[:3, :3], axis=0)
        if np.any(spacing < 1e-6):
            raise InputError(field="A_ct_voxel", value=spacing, expected="non-zero voxel spacing")
        if np.any(spacing > 20 * MM):
            raise UnitsError(
                field="voxel spacing",
                value=f"{spacing} m",
                expected="≤ 20 mm in metres; the values look like millimetres",
            )
        D = A[:3, :3] / spacing
        if np.max(np.abs(D.T @ D - np.eye(3))) > 1e-4:
            raise InputError(
                field="A_ct_voxel",
                value="non-orthogonal axes",
                expected="orthogonal voxel axes (no shear / gantry tilt)",
            )
        object.__setattr__(self, "hu", hu)
        object.__setattr__(self, "A_ct_voxel", A)

    @staticmethod
    def from_array(
        hu: ArrayLike,
        spacing: ArrayLike,
        origin: ArrayLike = (0, 0, 0),
        directions: ArrayLike | None = None,
        series_uid: str = "",
    ) -> CTVolume:
        """A volume from ``hu[k, j, i]``, ``spacing`` (di, dj, dk) [m], the ct position of
        voxel (0, 0, 0) [m] and the unit direction columns of i, j, k (default identity)."""
        sp = as_array(spacing, (3,), "spacing")
        D = np.eye(3) if directions is None else as_array(directions, (3, 3), "directions")
        A = make_transform(None, origin)
        A[:3, :3] = D * sp
        return CTVolume(np.asarray(hu), A, series_uid)

    # --- geometry -------------------------------------------------------------------------

    @property
    def dims(self) -> tuple[int, int, int]:
        """(ni, nj, nk): columns, rows, slices."""
        nk, nj, ni = self.hu.shape
        return ni, nj, nk

    @property
    def spacing(self) -> Array:
        """(di, dj, dk) voxel spacing [m]."""
        return np.linalg.norm(self.A_ct_voxel[:3, :3], axis=0)

    @property
    def directions(self) -> Array:
        """3×3 unit direction columns of the i, j, k axes in ct."""
        return self.A_ct_voxel[:3, :3] / self.spacing

    @property
    def origin(self) -> Array:
        """ct position [m] of the centre of voxel (0, 0, 0)."""
        return self.A_ct_voxel[:3, 3].copy()

    @property
    def center(self) -> Array:
        """ct position [m] of the centre of the volume."""
        return self.voxel_to_ct((np.asarray(self.dims) - 1) / 2.0)

    def voxel_to_ct(self, ijk: ArrayLike) -> Array:
        """ct points [m] of (fractional) voxel indices (i, j, k), shape (3,) or (N, 3)."""
        return apply(self.A_ct_voxel, ijk)

    def ct_to_voxel(self, p_ct: ArrayLike) -> Array:
        """Fractional voxel indices (i, j, k) of ct points [m]."""
        return apply(np.linalg.inv(self.A_ct_voxel), p_ct)

    def contains(self, p_ct: ArrayLike) -> NDArray[np.bool_]:
        """True for points inside the sampled grid (between the outer voxel centres)."""
        ijk = self.ct_to_voxel(p_ct)
        hi = np.asarray(self.dims) - 1
        return np.all((ijk >= -1e-9) & (ijk <= hi + 1e-9), axis=-1)

    def sample(self, p_ct: ArrayLike, order: int = 1, cval: float = AIR_HU) -> NDArray[np.float32]:
        """HU at ct points (any leading shape, last axis 3); ``cval`` outside."""
        p = np.asarray(p_ct, dtype=np.float64)
        ijk = self.ct_to_voxel(p.reshape(-1, 3))
        coords = ijk[:, ::-1].T  # (k, j, i) order of hu
        vals = map_coordinates(
            self.hu, coords, order=order, mode="constant", cval=cval, prefilter=order > 1
        )
        return vals.reshape(p.shape[:-1]).astype(np.float32)

    # --- slices ---------------------------------------------------------------------------

    def slice(
        self,
        T_ct_center: ArrayLike,
        width: float = DEFAULT_EXTENT,
        height: float = DEFAULT_EXTENT,
        pixel_size: float | None = None,
        order: int = 1,
    ) -> Slice:
        """Resample the plane whose pose ``T_ct_center`` has its origin at the image centre
        (x → columns, y → rows); ``width``/``height``/``pixel_size`` [m]."""
        T = as_array(T_ct_center, (4, 4), "T_ct_center")
        px = float(np.min(self.spacing)) if pixel_size is None else float(pixel_size)
        if not (1e-6 <= px <= 20 * MM):
            raise InputError(
                field="pixel_size", value=f"{px:g} m", expected="1 µm – 20 mm in metres"
            )
        for name, v in (("width", width), ("height", height)):
            if not (np.isfinite(v) and px <= v <= 2.0):
                raise InputError(
                    field=name, value=f"{v:g} m", expected="between one pixel and 2 m (metres)"
                )
        W, H = round(width / px), round(height / px)
        T_ct_plane = T @ make_transform(None, (-(W - 1) / 2 * px, -(H - 1) / 2 * px, 0.0))
        u, v = np.meshgrid(np.arange(W) * px, np.arange(H) * px)
        local = np.stack([u, v, np.zeros_like(u)], axis=-1)
        image = self.sample(apply(T_ct_plane, local.reshape(-1, 3)).reshape(H, W, 3), order)
        return Slice(image, T_ct_plane, px)

    def _through(self, point: ArrayLike, x: ArrayLike, y: ArrayLike, **kw: float) -> Slice:
        R = np.column_stack([x, y, np.cross(x, y)]).astype(np.float64)
        return self.slice(make_transform(R, as_array(point, (3,), "point")), **kw)

    def axial(self, point: ArrayLike, **kw: float) -> Slice:
        """Axial plane (normal +z) through ``point``: patient left to the image right,
        anterior up (radiological convention)."""
        return self._through(point, (1, 0, 0), (0, 1, 0), **kw)

    def coronal(self, point: ArrayLike, **kw: float) -> Slice:
        """Coronal plane (normal +y) through ``point``: patient left right, superior up."""
        return self._through(point, (1, 0, 0), (0, 0, -1), **kw)

    def sagittal(self, point: ArrayLike, **kw: float) -> Slice:
        """Sagittal plane (normal −x) through ``point``: anterior left, superior up."""
        return self._through(point, (0, 1, 0), (0, 0, -1), **kw)

    def along_axis(
        self,
        T_ct_path: ArrayLike,
        angle: float = 0.0,
        width: float = 20 * MM,
        before: float = 5 * MM,
        after: float = 20 * MM,
        pixel_size: float | None = None,
    ) -> Slice:
        """Oblique slice containing the planned axis (path z, pointing down the image).

        The in-plane horizontal is path x rotated by ``angle`` [rad] about path z; rows
        cover depths from ``−before`` to ``after`` [m] along the axis from the entry.
        """
        T = as_array(T_ct_path, (4, 4), "T_ct_path")
        x_p, y_p, z_p = T[:3, 0], T[:3, 1], T[:3, 2]
        u = np.cos(angle) * x_p + np.sin(angle) * y_p
        centre = T[:3, 3] + z_p * (after - before) / 2.0
        R = np.column_stack([u, z_p, np.cross(u, z_p)])
        return self.slice(make_transform(R, centre), width, before + after, pixel_size)

    def across_axis(
        self,
        T_ct_path: ArrayLike,
        depth: float = 0.0,
        size: float = 20 * MM,
        pixel_size: float | None = None,
    ) -> Slice:
        """Cross-section perpendicular to the planned axis at ``depth`` [m] from the entry
        (x → path x, y → path y, looking down the drill)."""
        T = as_array(T_ct_path, (4, 4), "T_ct_path")
        T_c = T.copy()
        T_c[:3, 3] = T[:3, 3] + depth * T[:3, 2]
        return self.slice(T_c, size, size, pixel_size)
