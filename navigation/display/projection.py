"""Orthographic view directions, the region of interest and the CT backgrounds of the views.

The paper's GUI shows the scene in a top, a front and a lateral view (III.B.2.c, Fig. 11).
A :class:`ViewSpec` names the CT directions (LPS, metres) that point right and up on the
screen; the viewer looks along ``−(right × up)``, so every view is a true (unmirrored)
picture:

* top — from above, the viewer in front of the patient: patient left → right, posterior up;
* front — from the front: patient left → right, superior up;
* lateral — from the implant's side (patient left for quadrants 2/3, right for 1/4):
  superior up, anterior toward the screen edge nearer the face.

A :class:`Window` is the cube of interest (centred on the implant) the views show.  The CT
background of a view is its maximum-intensity projection (:func:`mip`) over the window —
exact and fast (a max along an array axis) when the voxel axes are aligned with the view
axes, resampled otherwise — and the 3-D view shows a sparse cloud of the bone surface
(:func:`surface_points`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import binary_erosion

from planning.ct import AIR_HU, CTVolume
from planning.errors import InputError
from planning.plan import Implant
from planning.se3 import Array, apply

MM = 1e-3


@dataclass(frozen=True)
class ViewSpec:
    """An orthographic view: unit ct directions ``right`` and ``up`` of the screen."""

    name: str
    right: tuple[float, float, float]
    up: tuple[float, float, float]

    def __post_init__(self) -> None:
        r, u = np.asarray(self.right, float), np.asarray(self.up, float)
        if not (
            np.isclose(np.linalg.norm(r), 1)
            and np.isclose(np.linalg.norm(u), 1)
            and abs(r @ u) < 1e-9
        ):
            raise InputError(
                field=f"view '{self.name}'.right/up",
                value=np.stack([r, u]),
                expected="two orthogonal unit vectors",
            )

    @property
    def P(self) -> Array:
        """2×3 projection: ``(h, v) = P @ p_ct``."""
        return np.array([self.right, self.up], dtype=np.float64)

    @property
    def toward_viewer(self) -> Array:
        return np.cross(self.right, self.up)

    def project(self, p_ct: ArrayLike) -> Array:
        """Screen coordinates (h, v) [m] of ct points (shape (3,) or (N, 3))."""
        return np.asarray(p_ct, dtype=np.float64) @ self.P.T


TOP = ViewSpec("top", (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
FRONT = ViewSpec("front", (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))
LATERAL_LEFT = ViewSpec("lateral", (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
LATERAL_RIGHT = ViewSpec("lateral", (0.0, -1.0, 0.0), (0.0, 0.0, 1.0))


def views_for(implant: Implant) -> tuple[ViewSpec, ViewSpec, ViewSpec]:
    """(top, front, lateral) for the implant's side of the jaw."""
    return TOP, FRONT, LATERAL_LEFT if implant.fdi.side == "left" else LATERAL_RIGHT


@dataclass(frozen=True)
class Window:
    """Axis-aligned cube of interest in ct: ``center`` [m] and ``half`` size [m]."""

    center: Array
    half: float

    @staticmethod
    def around(implant: Implant, size: float = 70 * MM) -> Window:
        """The cube of edge ``size`` [m] around the planned osteotomy: centred on its middle
        moved back out of the bone by 15 % of ``size`` (the approaching drill stays in view)."""
        if not (np.isfinite(size) and 10 * MM <= size <= 500 * MM):
            raise InputError(field="view_size", value=size, expected="10–500 mm in metres")
        mid = 0.5 * (implant.entry + implant.drill_end) - 0.15 * float(size) * implant.axis
        return Window(mid, 0.5 * float(size))

    def limits(self, spec: ViewSpec) -> tuple[tuple[float, float], tuple[float, float]]:
        """(h, v) axis limits [m] of the window in a view."""
        h, v = spec.project(self.center)
        return (h - self.half, h + self.half), (v - self.half, v + self.half)

    @property
    def corners(self) -> Array:
        s = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
        return self.center + self.half * s


class MipImage(NamedTuple):
    """A view background: ``image`` [HU] (row 0 at the bottom, i.e. ``origin='lower'``)
    covering ``extent`` = (h_left, h_right, v_bottom, v_top) [m], increasing."""

    image: NDArray[np.float32]
    extent: tuple[float, float, float, float]


def _aligned_axes(volume: CTVolume, spec: ViewSpec) -> tuple[int, int, int, float, float] | None:
    """Voxel axes (i=0, j=1, k=2) along right, up and depth with the signs of right and
    up, when the voxel axes are the view axes up to sign; else ``None``."""
    D = volume.directions
    cr, cu = spec.P @ D  # cosines of each voxel axis with right / up
    ar, au = int(np.argmax(np.abs(cr))), int(np.argmax(np.abs(cu)))
    if ar == au or abs(abs(cr[ar]) - 1) > 1e-6 or abs(abs(cu[au]) - 1) > 1e-6:
        return None
    return ar, au, 3 - ar - au, float(np.sign(cr[ar])), float(np.sign(cu[au]))


def _crop(volume: CTVolume, window: Window) -> tuple[slice, slice, slice]:
    """Voxel index ranges (i, j, k) covering the window."""
    ijk = volume.ct_to_voxel(window.corners)
    lo = np.clip(np.floor(ijk.min(axis=0)).astype(int), 0, None)
    hi = np.minimum(np.ceil(ijk.max(axis=0)).astype(int) + 1, volume.dims)
    return tuple(slice(int(a), int(max(a, b))) for a, b in zip(lo, hi))  # type: ignore[return-value]


def mip(volume: CTVolume, spec: ViewSpec, window: Window, max_pixels: int = 300) -> MipImage:
    """Maximum-intensity projection of the window along the view direction."""
    axes = _aligned_axes(volume, spec)
    if axes is None:
        return _mip_resampled(volume, spec, window, max_pixels)
    ar, au, ad, sr, su = axes
    si, sj, sk = _crop(volume, window)
    sub = volume.hu[sk, sj, si]  # (k, j, i)
    if sub.size == 0:
        return _mip_resampled(volume, spec, window, max_pixels)
    hu_axis = {0: 2, 1: 1, 2: 0}  # voxel axis -> axis of hu[k, j, i]
    img = sub.max(axis=hu_axis[ad])
    # remaining hu axes are in increasing hu-axis order; rows must follow `up`, cols `right`
    if hu_axis[au] > hu_axis[ar]:
        img = img.T
    if sr < 0:
        img = img[:, ::-1]
    if su < 0:
        img = img[::-1, :]
    start = np.array([s.start for s in (si, sj, sk)], float)
    stop = np.array([s.stop - 1 for s in (si, sj, sk)], float)
    corner_lo = np.where(
        [sr < 0 if a == ar else su < 0 if a == au else False for a in range(3)], stop, start
    )
    p0 = volume.voxel_to_ct(corner_lo)
    h0, v0 = spec.project(p0)
    dr, du = volume.spacing[ar], volume.spacing[au]
    H, W = img.shape
    extent = (h0 - dr / 2, h0 + (W - 0.5) * dr, v0 - du / 2, v0 + (H - 0.5) * du)
    return MipImage(np.ascontiguousarray(img, dtype=np.float32), extent)


def _mip_resampled(volume: CTVolume, spec: ViewSpec, window: Window, max_pixels: int) -> MipImage:
    px = max(float(np.min(volume.spacing)), 2 * window.half / max_pixels)
    n = max(2, round(2 * window.half / px))
    (h0, h1), (v0, v1) = window.limits(spec)
    hs = np.linspace(h0 + px / 2, h1 - px / 2, n)
    vs = np.linspace(v0 + px / 2, v1 - px / 2, n)
    d = spec.toward_viewer
    dc = float(d @ window.center)
    ds = np.linspace(dc - window.half, dc + window.half, n)
    R = np.stack([spec.right, spec.up, d])  # rows
    img = np.full((n, n), AIR_HU, dtype=np.float32)
    H, V = np.meshgrid(hs, vs)
    for depth in ds:
        local = np.stack([H, V, np.full_like(H, depth)], axis=-1)
        np.maximum(img, volume.sample(local @ R), out=img)
    return MipImage(img, (h0, h1, v0, v1))


def surface_points(
    volume: CTVolume,
    window: Window,
    threshold_hu: float = 800.0,
    max_points: int = 2500,
    seed: int = 0,
) -> Array:
    """A sparse, seeded sample (≤ ``max_points``, (N, 3) [m] ct) of the centres of bone-surface
    voxels (above ``threshold_hu`` with a 6-neighbour below it) inside the window."""
    si, sj, sk = _crop(volume, window)
    sub = volume.hu[sk, sj, si] > threshold_hu
    if not sub.any():
        return np.zeros((0, 3))
    surf = sub & ~binary_erosion(sub, border_value=0)
    k, j, i = np.nonzero(surf)
    ijk = np.stack([i + si.start, j + sj.start, k + sk.start], axis=1).astype(np.float64)
    if len(ijk) > max_points:
        ijk = ijk[np.sort(np.random.default_rng(seed).choice(len(ijk), max_points, replace=False))]
    return apply(volume.A_ct_voxel, ijk)
