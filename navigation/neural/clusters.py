"""Grouping one camera's blobs into candidate marker clusters (single linkage).

The network classifies one cluster at a time.  The LEDs of a marker are chained by 20 mm
neighbour segments, so in the image they form a connected group whose largest minimum-spanning-
tree edge is at most ``f · gap / Z`` px; blobs closer than that gap are linked.  Clusters larger
than the network's input are split at their longest spanning-tree edge, and so can a cluster the
network rejects (two markers side by side in the image), see
:meth:`navigation.neural.recognizer.NeuralRecognizer.recognize`.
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


def cluster_blobs(
    px: ArrayLike, gap_px: float, max_points: int = MAX_POINTS, min_points: int = MIN_POINTS
) -> list[Array]:
    """Single-linkage clusters of blob centroids ``px`` (N, 2) [px] linked below ``gap_px``.

    Returns index arrays into ``px`` (sorted, each with ``min_points`` to ``max_points``
    entries), largest clusters first; oversize clusters are split at their longest edge.
    """
    px = as_array(px, (None, 2), "px")
    if not gap_px > 0:
        raise InputError(field="gap_px", value=gap_px, expected="a positive distance [px]")
    if len(px) < min_points:
        return []
    d = squareform(pdist(px))
    _, labels = connected_components(d <= gap_px, directed=False)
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
