"""Camera-independent input of the neural recognizer: blobs → view-normalized 2-D point sets.

The network never sees pixels.  A cluster of blob centroids from one camera is

1. undistorted and turned into viewing rays with ``K⁻¹`` (camera model, paper III.B Fig. 6a);
2. re-expressed in a *view frame*: a virtual camera rotated about the optical centre so that its
   z axis is the mean ray of the cluster (:func:`view_frames`).  In that frame the cluster sits
   on the optical axis, so the image of a marker depends only on the marker's rotation and
   distance, not on where in the image it appears, and a rotation of the marker about the line of
   sight is *exactly* a rotation of the point set about the origin of the view image plane;
3. projected on the view image plane (``q = (x/z, y/z)``, unitless, ≈ size / distance).

Rotation invariance of the recognizer is then obtained **by construction** in
:mod:`navigation.neural.model`: everything the network computes from ``q`` is a function of
rotation-invariant quantities (distances, dot and cross products of centred points), except the
rotation head, which is built equivariant.  Doing it by construction rather than by canonicalising
(e.g. a PCA frame) avoids the frame flips of near-symmetric point sets (the T pattern, three
collinear LEDs), where a canonical axis is undefined and a tiny noise turns it by 180°.

The pose found in the view frame, ``R_view_marker``, is mapped back by
``R_cam_marker = R_cam_view @ R_view_marker``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from planning.errors import InputError, ShapeError
from planning.se3 import Array, as_array

#: Most points the network takes in one cluster (8 LEDs of the largest custom marker + strays).
MAX_POINTS = 12
#: Fewest points that can be a marker (3 LEDs: 2 of 5 hidden).
MIN_POINTS = 3


class ViewPoints(NamedTuple):
    """A cluster in its view frame.

    ``q``: (N, 2) coordinates on the view image plane (unitless ``x/z, y/z``);
    ``R_cam_view``: (3, 3) rotation of the view frame in ``cam`` (the camera the pixels came from).
    """

    q: Array
    R_cam_view: Array


def pixels_to_rays(camera, px: ArrayLike) -> Array:
    """Viewing rays ``(x, y, 1)`` in the camera frame of distorted pixel coordinates (N, 2) [px].

    ``camera`` is a :class:`navigation.vision.camera.PinholeCamera` (its ``normalize`` undistorts).
    """
    px = as_array(px, (None, 2), "px")
    xy = np.asarray(camera.normalize(px), dtype=np.float64).reshape(-1, 2)
    x, y = xy[:, 0], xy[:, 1]
    return np.column_stack([x, y, np.ones(len(x))])


def view_frames(z_axes: ArrayLike) -> Array:
    """Rotations (M, 3, 3) whose third columns are the unit vectors of ``z_axes`` (M, 3).

    The roll is fixed by projecting the camera x axis (or y when parallel); any roll would do —
    the network is equivariant to it — but it must be deterministic.
    """
    z = np.asarray(z_axes, dtype=np.float64).reshape(-1, 3)
    n = np.linalg.norm(z, axis=1, keepdims=True)
    if np.any(n < 1e-12):
        raise InputError(field="z_axes", value="a zero vector", expected="non-zero ray directions")
    z = z / n
    hint = np.tile([1.0, 0.0, 0.0], (len(z), 1))
    close = np.abs(z[:, 0]) > 0.99
    hint[close] = (0.0, 1.0, 0.0)
    x = hint - np.sum(hint * z, axis=1, keepdims=True) * z
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=2)


def rays_to_view(rays: Array, mask: Array | None = None) -> tuple[Array, Array]:
    """Batch view normalisation: rays (M, N, 3) (+ validity mask (M, N)) → ``q`` (M, N, 2) and
    ``R_cam_view`` (M, 3, 3).  Padded entries of ``q`` are zero."""
    rays = np.asarray(rays, dtype=np.float64)
    if mask is None:
        mask = np.ones(rays.shape[:2], dtype=bool)
    unit = rays / np.linalg.norm(rays, axis=2, keepdims=True)
    unit = np.where(mask[..., None], unit, 0.0)
    mean = unit.sum(axis=1)
    R_cam_view = view_frames(mean)
    v = np.einsum("mji,mnj->mni", R_cam_view, unit)  # R_view_cam @ ray
    z = np.where(mask, v[..., 2], 1.0)
    if np.any(z <= 1e-9):
        raise InputError(
            field="px", value="a ray at ≥ 90° from the cluster's mean ray", expected="one cluster"
        )
    q = np.where(mask[..., None], v[..., :2] / z[..., None], 0.0)
    return q, R_cam_view


def view_normalize(camera, px: ArrayLike) -> ViewPoints:
    """One cluster of distorted pixel centroids (N, 2) [px] → :class:`ViewPoints`."""
    rays = pixels_to_rays(camera, px)
    if len(rays) == 0:
        raise ShapeError(field="px", value="0 points", expected="at least one blob centroid")
    q, R = rays_to_view(rays[None])
    return ViewPoints(q[0], R[0])


def pad_clusters(clusters: list[Array], max_points: int = MAX_POINTS) -> tuple[Array, Array]:
    """Stack clusters of ``q`` (each (n ≤ max_points, 2)) into ``q`` (M, max_points, 2) and a
    boolean mask (M, max_points)."""
    q = np.zeros((len(clusters), max_points, 2))
    mask = np.zeros((len(clusters), max_points), dtype=bool)
    for i, c in enumerate(clusters):
        c = np.asarray(c, dtype=np.float64).reshape(-1, 2)
        if len(c) > max_points:
            raise ShapeError(
                field=f"clusters[{i}]", value=f"{len(c)} points", expected=f"≤ {max_points}"
            )
        q[i, : len(c)] = c
        mask[i, : len(c)] = True
    return q, mask
