"""The marker tables every stage of the identification reads, and one frame's noise.

Built once per marker set (:func:`marker_tables`) and never changed afterwards: the
arrays are read-only.  :class:`MarkerTables` holds the LED geometry padded to the largest
marker (``n_max`` LEDs; padded rows are not ``valid``), the normals that the facing gate
uses, the fragile LED subsets and the centred models of the full-marker fits.
:class:`FrameNoise` is what a frame contributes besides its points: their distance
matrix, viewing rays and the variances of the noise model
(:class:`~navigation.markers.identify.config.NoiseModel`), computed once per frame
(:func:`frame_noise`) and shared by the cluster shortcut, the seeds and the gates.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy.spatial.distance import cdist

from navigation.markers.batch_fit import is_fragile
from navigation.markers.geometry import MarkerGeometry
from navigation.markers.identify.config import NoiseModel
from navigation.markers.identify.seeds import FAR_M
from planning.se3 import Array


def readonly(a: Array) -> Array:
    """``a`` with its ``writeable`` flag cleared (tables are shared, never changed)."""
    a.flags.writeable = False
    return a


class MarkerTables(NamedTuple):
    """Per-marker arrays of J markers padded to ``n_max`` LEDs (read-only).

    Attributes:
        names: the markers' names, in the order of the marker list.
        n_leds: (J,) LED count of each marker.
        n_max: the largest LED count.
        leds: (J, n_max, 3) LED positions in the marker frame [m] (zero where padded).
        valid: (J, n_max) which LED rows exist.
        dist: (J, n_max, n_max) LED-to-LED distances [m] (:data:`FAR_M` where padded).
        normals: (J, 3) marker normals in the marker frame (zero without one).
        has_normal: (J,) which markers have a normal (the facing gate applies).
        fragile: (J, 2**n_max) per LED subset (bit mask), whether a pose on it hinges on
            one LED (:func:`navigation.markers.batch_fit.is_fragile`).
        bits: (n_max,) ``1 << i``: a used-LED row times this is its subset's mask.
        centroid: (J, 3) centroid of each marker's LEDs [m].
        centred_T: (J, 3, n_max) the LEDs about that centroid, transposed [m].
    """

    names: tuple[str, ...]
    n_leds: Array
    n_max: int
    leds: Array
    valid: Array
    dist: Array
    normals: Array
    has_normal: Array
    fragile: Array
    bits: Array
    centroid: Array
    centred_T: Array


def marker_tables(markers: Sequence[MarkerGeometry]) -> MarkerTables:
    """The :class:`MarkerTables` of ``markers`` (marker ``j`` is the index in the list).

    Args:
        markers: the marker geometries, at least one.

    Returns:
        The read-only tables.
    """
    J = len(markers)
    n_leds = np.array([m.n_leds for m in markers])
    n_max = int(n_leds.max())
    leds = np.zeros((J, n_max, 3))
    valid = np.zeros((J, n_max), dtype=bool)
    dist = np.full((J, n_max, n_max), FAR_M)
    normals = np.zeros((J, 3))
    has_normal = np.zeros(J, dtype=bool)
    for j, m in enumerate(markers):
        n = m.n_leds
        leds[j, :n] = m.leds
        valid[j, :n] = True
        dist[j, :n, :n] = m.distances
        if m.normal is not None:
            normals[j] = m.normal
            has_normal[j] = True
    fragile = np.zeros((J, 1 << n_max), dtype=bool)
    for j, m in enumerate(markers):
        for mask in range(1 << m.n_leds):
            used = [i for i in range(m.n_leds) if mask >> i & 1]
            fragile[j, mask] = len(used) >= 3 and is_fragile(m.leds[used])
    centroid = np.array([leds[j, : m.n_leds].mean(axis=0) for j, m in enumerate(markers)])
    centred_T = (leds - centroid[:, None, :]).transpose(0, 2, 1).copy()
    return MarkerTables(
        names=tuple(m.name for m in markers),
        n_leds=readonly(n_leds),
        n_max=n_max,
        leds=readonly(leds),
        valid=readonly(valid),
        dist=readonly(dist),
        normals=readonly(normals),
        has_normal=readonly(has_normal),
        fragile=readonly(fragile),
        bits=readonly((1 << np.arange(n_max)).astype(np.intp)),
        centroid=readonly(centroid),
        centred_T=readonly(centred_T),
    )


class FrameNoise(NamedTuple):
    """One frame's K points with their distances and noise (:func:`frame_noise`).

    Attributes:
        P: (K, 3) the points in ``cam`` [m].
        D: (K, K) their distance matrix [m].
        rays: (K, 3) unit viewing rays from the rig centre.
        var_ray: (K,) variance along the ray [m²] (``NoiseModel.sigmas``).
        var_lat: (K,) variance across the ray [m²].
        s2: (K,) total variance (trace of the error ellipsoid) [m²]: the unweighted fit
            mixes the points' anisotropic errors, so residuals are normalised by it.
    """

    P: Array
    D: Array
    rays: Array
    var_ray: Array
    var_lat: Array
    s2: Array

    def subset(self, idx: Array) -> FrameNoise:
        """The same frame restricted to the points ``idx`` (K',) (renumbered 0..K'−1)."""
        return FrameNoise(
            self.P[idx],
            self.D[np.ix_(idx, idx)],
            self.rays[idx],
            self.var_ray[idx],
            self.var_lat[idx],
            self.s2[idx],
        )


def frame_noise(P: Array, noise: NoiseModel) -> FrameNoise:
    """Distances, rays and variances of the points ``P`` (K, 3) [m] under ``noise``.

    The variances are those of :meth:`NoiseModel.sigmas` (without its guard against a
    point at the rig centre, which triangulation never yields).

    Args:
        P: (K, 3) float64 points in ``cam`` [m].
        noise: the rig's triangulation noise model.

    Returns:
        The frame's :class:`FrameNoise`.
    """
    v = P - noise.rig_center
    z2 = np.einsum("ij,ij->i", v, v)
    k = noise.centroid_noise_px / noise.focal_px
    tol2 = noise.led_tolerance_m**2
    var_lat = z2 * k**2 + tol2
    var_ray = (z2 * z2) * (2.0 * (k / noise.baseline_m) ** 2) + tol2
    s2 = var_ray + 2.0 * var_lat
    rays = v / np.sqrt(z2)[:, None]
    return FrameNoise(P, cdist(P, P), rays, var_ray, var_lat, s2)


__all__ = ["FrameNoise", "MarkerTables", "frame_noise", "marker_tables", "readonly"]
