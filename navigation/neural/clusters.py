"""Grouping one camera's blobs into candidate marker clusters (single linkage).

The network classifies one cluster at a time.  The LEDs of a marker are chained by 20 mm
neighbour segments, so in the image they form a connected group whose largest minimum-spanning-
tree edge is at most ``f · gap / Z`` px; blobs closer than that gap are linked.  Clusters larger
than the network's input are split at their longest spanning-tree edge, and so can a cluster the
network rejects (two markers side by side in the image), see
:meth:`navigation.neural.recognizer.NeuralRecognizer.recognize`.

The components of the "closer than the gap" graph: for the handful of blobs of one image
(N ≤ :data:`MAX_DENSE`) by min-label propagation with pointer jumping (Shiloach–Vishkin style)
on the dense adjacency matrix — a few vectorised passes, where
:func:`scipy.sparse.csgraph.connected_components`'s input checks and sparse conversion cost
~0.1–0.3 ms a call, more than the whole search; beyond, by scipy.  Both give the same
clusters (tested).
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import combinations

import numpy as np
from numpy.typing import ArrayLike
from scipy.sparse.csgraph import connected_components, minimum_spanning_tree
from scipy.spatial.distance import pdist, squareform

from navigation.neural.features import MAX_POINTS, MIN_POINTS
from planning.errors import InputError
from planning.se3 import Array, as_array

#: Above this many blobs the components are left to scipy (the dense N × N matrix grows).
MAX_DENSE = 200


def marker_gap(markers: Sequence, max_hidden: int = 1) -> float:
    """Largest spanning-tree edge [m] among the LEDs of any marker with up to ``max_hidden``
    LEDs hidden (≥ 3 kept): the distance at which a marker's blobs must still be linked."""
    gap = 0.0
    for m in markers:
        leds = np.asarray(m.leds, dtype=np.float64)
        n = len(leds)
        for k in range(0, min(max_hidden, n - MIN_POINTS) + 1):
            for hidden in combinations(range(n), k):
                keep = np.delete(leds, list(hidden), axis=0)
                mst = minimum_spanning_tree(squareform(pdist(keep))).toarray()
                gap = max(gap, float(mst.max()))
    return gap


def default_gap_px(camera, markers: Sequence, near: float = 0.3, max_hidden: int = 1) -> float:
    """Linking distance [px] for ``markers`` seen by ``camera`` no closer than ``near`` [m]."""
    if not near > 0:
        raise InputError(field="near", value=near, expected="a positive distance [m]")
    f = max(float(camera.K[0, 0]), float(camera.K[1, 1]))
    return 1.05 * f * marker_gap(markers, max_hidden) / near


def split_longest_edge(px: Array, index: Array) -> list[Array]:
    """Split the cluster ``index`` (into ``px``) in two at its longest spanning-tree edge."""
    if len(index) < 2:
        return [index]
    d = squareform(pdist(px[index]))
    mst = minimum_spanning_tree(d).tocoo()
    k = int(np.argmax(mst.data))
    keep = np.ones(len(mst.data), dtype=bool)
    keep[k] = False
    n = len(index)
    graph = np.zeros((n, n))
    graph[mst.row[keep], mst.col[keep]] = 1.0
    _, labels = connected_components(graph, directed=False)
    return [index[labels == lab] for lab in np.unique(labels)]


def components(adjacency: Array) -> Array:
    """Component label of each node of a symmetric boolean adjacency matrix (N, N) with a true
    diagonal: the smallest node index of its component."""
    n = len(adjacency)
    label = np.arange(n)
    while True:
        new = np.where(adjacency, label[None, :], n).min(1)
        new = new[new]  # pointer jumping: a node takes its label's label
        if np.array_equal(new, label):
            return label
        label = new


def cluster_blobs(
    px: ArrayLike,
    gap_px: float,
    max_points: int = MAX_POINTS,
    min_points: int = MIN_POINTS,
    *,
    dense: bool | None = None,
) -> list[Array]:
    """Single-linkage clusters of blob centroids ``px`` (N, 2) [px] linked below ``gap_px``.

    Returns index arrays into ``px`` (sorted, each with ``min_points`` to ``max_points``
    entries), largest clusters first; oversize clusters are split at their longest edge.
    ``dense``: force the dense (True) or the scipy (False) components (default: dense for
    N ≤ :data:`MAX_DENSE`).
    """
    px = as_array(px, (None, 2), "px")
    if not gap_px > 0:
        raise InputError(field="gap_px", value=gap_px, expected="a positive distance [px]")
    if len(px) < min_points:
        return []
    if len(px) <= MAX_DENSE if dense is None else dense:
        diff = px[:, None, :] - px[None, :, :]
        labels = components(np.sqrt((diff * diff).sum(-1)) <= gap_px)
    else:
        _, labels = connected_components(squareform(pdist(px)) <= gap_px, directed=False)
    todo = [np.flatnonzero(labels == lab) for lab in np.unique(labels)]
    out: list[Array] = []
    while todo:
        idx = todo.pop()
        if len(idx) < min_points:
            continue
        if len(idx) > max_points:
            todo.extend(split_longest_edge(px, idx))
            continue
        out.append(np.sort(idx))
    out.sort(key=lambda a: (-len(a), int(a[0])))
    return out
