"""The labelled cluster batches of the neural recognizer's data, and the marker table.

A batch (:class:`Samples`) holds M clusters of blob centroids padded to P points, each as the
network sees it (view-plane coordinates, :mod:`navigation.neural.features`) with its labels:
the class (marker index, ``len(markers)`` = unknown), each point's *slot* (a global LED index:
marker ``c``'s LED ``k`` is ``slot_offsets[c] + k``; ``n_slots`` = stray), the rotation of the
marker in the view frame and the ground-truth pose.  :class:`MarkerTable` is the markers as
padded arrays; :func:`finish_samples` turns simulated pixels and labels into a batch.  The
samples themselves are simulated by :mod:`navigation.neural.dataset`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from navigation.neural.congruence import congruent_views
from navigation.neural.features import rays_to_view
from planning.errors import InputError
from planning.se3 import Array


class Samples(NamedTuple):
    """A batch of M clusters, padded to P points (``mask`` marks the real ones).

    q (M, P, 2) view-plane coordinates; mask (M, P); R_cam_view (M, 3, 3); cls (M,) class index
    (``n_markers`` = unknown); slot (M, P) global LED slot (``n_slots`` = stray, −1 = padding);
    led (M, P) LED index within the sample's marker (−1 = stray or padding); R_view_marker
    (M, 3, 3) (identity for unknown); T_cam_marker (M, 4, 4) ground truth [m] (identity for
    unknown); px (M, P, 2) noisy distorted pixel centroids; n_hidden (M,) LEDs not in the
    cluster; noise_px (M,) centroid noise σ [px].
    """

    q: Array
    mask: Array
    R_cam_view: Array
    cls: Array
    slot: Array
    led: Array
    R_view_marker: Array
    T_cam_marker: Array
    px: Array
    n_hidden: Array
    noise_px: Array
    congruent: Array
    marker: Array

    def __len__(self) -> int:  # type: ignore[override]
        return int(self.cls.shape[0])

    def subset(self, index) -> Samples:
        return Samples(*(np.asarray(a)[index] for a in self))


def concatenate(parts: Sequence[Samples]) -> Samples:
    """Join batches of samples (same P)."""
    return Samples(*(np.concatenate([getattr(p, f) for p in parts]) for f in Samples._fields))


class MarkerTable(NamedTuple):
    """The markers as padded arrays: leds (C, L, 3) [m], valid (C, L), normals (C, 3) (zero for
    omnidirectional LEDs), offsets (C,) first slot of each marker, n_slots, and congruent
    (C, 2**L): ``congruent[c, bits]`` is true when the view of marker ``c`` showing the LEDs of
    bit mask ``bits`` is congruent to a view of another marker."""

    leds: Array
    valid: Array
    normals: Array
    offsets: Array
    n_slots: int
    congruent: Array


def marker_table(markers: Sequence) -> MarkerTable:
    """Pad the LED sets of ``markers`` (objects with ``leds`` (N, 3) and ``normal``)."""
    if len(markers) == 0:
        raise InputError(field="markers", value="[]", expected="at least one marker geometry")
    counts = [len(np.asarray(m.leds)) for m in markers]
    L = max(counts)
    leds = np.zeros((len(markers), L, 3))
    valid = np.zeros((len(markers), L), dtype=bool)
    normals = np.zeros((len(markers), 3))
    for c, m in enumerate(markers):
        leds[c, : counts[c]] = np.asarray(m.leds, dtype=np.float64)
        valid[c, : counts[c]] = True
        if m.normal is not None:
            n = np.asarray(m.normal, dtype=np.float64)
            normals[c] = n / np.linalg.norm(n)
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    congruent = np.zeros((len(markers), 2**L), dtype=bool)
    for c, mask_bits in congruent_views(markers):
        congruent[c, mask_bits] = True
    return MarkerTable(leds, valid, normals, offsets, int(sum(counts)), congruent)


def finish_samples(
    camera,
    rng: np.random.Generator,
    px: Array,
    keep: Array,
    slot: Array,
    led: Array,
    cls: Array,
    R_cam_marker: Array,
    T_cam_marker: Array,
    n_hidden: Array,
    sigma: Array,
    max_points: int,
    table: MarkerTable | None = None,
    present: Array | None = None,
) -> Samples:
    """Compact/shuffle kept points into ``max_points`` slots, undistort, view-normalise.

    ``px`` (M, K, 2) distorted pixels with ``keep`` (M, K) the points in each cluster and their
    ``slot`` / ``led`` labels (M, K); ``present`` (M,) the marker in each cluster (−1 = none),
    with ``table`` for the congruent-view flags.  ``rng`` shuffles the point order."""
    M = len(px)
    P = max_points
    if keep.shape[1] < P:  # pad every per-point array to P columns
        extra = P - keep.shape[1]
        keep = np.pad(keep, ((0, 0), (0, extra)))
        px = np.pad(px, ((0, 0), (0, extra), (0, 0)))
        slot = np.pad(slot, ((0, 0), (0, extra)), constant_values=-1)
        led = np.pad(led, ((0, 0), (0, extra)), constant_values=-1)
    key = np.where(keep, rng.random(keep.shape), np.inf)
    order = np.argsort(key, axis=1)[:, :P]
    take = np.take_along_axis
    mask = take(keep, order, 1)
    px = take(px, order[..., None], 1)
    slot = np.where(mask, take(slot, order, 1), -1)
    led = np.where(mask, take(led, order, 1), -1)
    px = np.where(mask[..., None], px, np.asarray(camera.K)[:2, 2])
    xy = np.asarray(camera.normalize(px.reshape(-1, 2)), dtype=np.float64).reshape(M, P, 2)
    x, y = xy[..., 0], xy[..., 1]
    rays = np.stack([x, y, np.ones_like(x)], axis=2)
    rays = np.where(mask[..., None], rays, (0.0, 0.0, 1.0))
    q, R_cam_view = rays_to_view(rays, mask)
    R_view_marker = np.einsum("mji,mjk->mik", R_cam_view, R_cam_marker)
    present = np.full(M, -1) if present is None else np.asarray(present)
    congruent = np.zeros(M, dtype=bool)
    if table is not None:
        known = present >= 0
        bits = np.where(led >= 0, np.left_shift(1, np.maximum(led, 0)), 0).sum(1)
        congruent[known] = table.congruent[present[known], bits[known]]
    return Samples(
        q,
        mask,
        R_cam_view,
        cls,
        slot,
        led,
        R_view_marker,
        T_cam_marker,
        px,
        n_hidden,
        sigma,
        congruent,
        present,
    )
