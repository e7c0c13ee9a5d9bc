"""The rest of a frame the windows tracked in part (:mod:`navigation.tracking.windowed`):
on a loss and at the periodic search the tracker searches the full frame for the markers
its windows did not find, and only for them
(:meth:`~navigation.tracking.tracker.Tracker.process`).

The full path's spots and stereo points are computed as ever; the points that are a
found marker's LED — the same left and right spots as in its windows, the same centroids
to float rounding (:mod:`navigation.vision.windows`) — are left out
(:func:`split_points`), the rest is identified among the other markers only (``skip`` of
:meth:`~navigation.markers.identify.identifier.Identifier.run`), and the frame's result
joins both (:func:`join`): the found markers' windowed poses, the others' from the rest.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np

from navigation.markers.pose import MarkerPose
from navigation.tracking.windowed import WindowedFrame
from navigation.vision.blob_config import Blobs
from navigation.vision.stereo import StereoPoints

#: Largest distance [px] between a window's spot and the full frame's same spot (the
#: same pixels summed in another order: float rounding, ≈ 1e-13 px on the benchmark).
SAME_SPOT_PX = 1e-6


class Split(NamedTuple):
    """The full frame's points split by :func:`split_points`.

    found: indices of the markers posed in the windows.
    used: indices into the windows' points of their LEDs (marker order).
    spot_left, spot_right: (len(used),) those LEDs' spots among the full frame's (−1: none).
    rest: the full frame's points that are not one of those LEDs.
    """

    found: list[int]
    used: list[int]
    spot_left: np.ndarray
    spot_right: np.ndarray
    rest: StereoPoints


def spot_index(centroids: np.ndarray, spots: np.ndarray) -> np.ndarray:
    """(M,) index among ``centroids`` (N, 2) [px] of each of ``spots`` (M, 2): the same
    spot (within :data:`SAME_SPOT_PX`), −1 for none."""
    if len(spots) == 0 or len(centroids) == 0:
        return np.full(len(spots), -1, dtype=np.intp)
    d = spots[:, None, :] - centroids[None]
    d *= d
    d2 = d[..., 0] + d[..., 1]
    near = d2.argmin(axis=1)
    return np.where(d2[np.arange(len(spots)), near] <= SAME_SPOT_PX**2, near, -1)


def split_points(left: Blobs, right: Blobs, points: StereoPoints, out: WindowedFrame) -> Split:
    """The full frame's ``points`` (on its spots ``left``, ``right``) less the LEDs of the
    markers posed in ``out`` (a point on the same two spots as one of them)."""
    wl, wr = out.blobs
    found = [j for j, mp in enumerate(out.poses) if mp.has_pose]
    used = [i for j in found for i in out.point_index[j]]
    wp = out.points
    ref_l = spot_index(left.centroids, wl.centroids[wp.left_index[used]])
    ref_r = spot_index(right.centroids, wr.centroids[wp.right_index[used]])
    stride = len(right.centroids) + 1
    pair = ref_l.astype(np.int64) * stride + ref_r
    key = points.left_index.astype(np.int64) * stride + points.right_index
    free = (~np.isin(key, pair[(ref_l >= 0) & (ref_r >= 0)])).nonzero()[0]
    rest = StereoPoints(
        points.points[free],
        points.reproj_error_px[free],
        points.left_index[free],
        points.right_index[free],
    )
    return Split(found, used, ref_l, ref_r, rest)


def join(
    names: Sequence[str],
    out: WindowedFrame,
    split: Split,
    new: Mapping[str, MarkerPose],
    new_index: Mapping[str, tuple[int, ...]],
) -> tuple[dict[str, MarkerPose], dict[str, tuple[int, ...]], StereoPoints]:
    """The frame's poses, point indices and points: the markers posed in ``out`` with
    their windowed poses and points (first), the others with ``new`` / ``new_index``
    (on ``split.rest``, after them), missing when in neither.  Spot indices are the full
    frame's."""
    wp, used, rest = out.points, split.used, split.rest
    n_used = len(used)
    points = StereoPoints(
        np.concatenate((wp.points[used].reshape(-1, 3), rest.points)),
        np.concatenate((wp.reproj_error_px[used], rest.reproj_error_px)),
        np.concatenate((split.spot_left, rest.left_index)).astype(np.intp),
        np.concatenate((split.spot_right, rest.right_index)).astype(np.intp),
    )
    poses: dict[str, MarkerPose] = {}
    index: dict[str, tuple[int, ...]] = {}
    at = 0
    for j, name in enumerate(names):
        if out.poses[j].has_pose:
            k = len(out.point_index[j])
            poses[name] = out.poses[j]
            index[name] = tuple(range(at, at + k))
            at += k
        elif name in new:
            poses[name] = new[name]
            index[name] = tuple(n_used + i for i in new_index[name])
        else:
            poses[name] = out.poses[j]  # missing
            index[name] = ()
    return poses, index, points


__all__ = ["SAME_SPOT_PX", "Split", "join", "split_points", "spot_index"]
