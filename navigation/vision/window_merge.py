"""The tracker's detection windows merged only where merging saves pixels, and the spots
that two overlapping windows both see counted once.

Why.  Merging every two windows closer than the morphology's reach into their bounding
box (as before) chains: with a dozen markers in view the boxes grow into one that covers
most of both images (12 markers and 50 strays: 443k of 614k pixels per pair, while the
windows themselves cover about 270k), so the windowed detection thresholded nearly the
full frame and saw the strays between the markers as well.

Rule.  Two windows ``a``, ``b`` are replaced by their bounding box only when the box has
no more pixels than the two have together, ``area(box) <= area(a) + area(b)`` — nested
windows, windows that share an edge and span the same rows (or columns), and windows that
overlap more than the box adds; windows apart, or overlapping only a little, stay apart
(:func:`merge_windows`).  Each window is detected on its own
(:func:`navigation.vision.windows.detect_in_windows`); a spot is found when it lies
wholly inside the accepted zone of one window (at least ``ρ + 1`` pixels from each edge
that is not the image border, ρ the morphology's reach), and then with exactly its
full-frame pixels and so the full-frame centroid.  A spot inside two overlapping windows
is found in both from the same pixels in the same raster order — the same sums, bit for
bit — and :func:`unique_spots` keeps one.  A spot cut by a window's edge is dropped, as
it always was for a window on its own; what changes is that a spot lying across the
edges of two neighbouring windows, in neither's accepted zone, is no longer rescued by
their bounding box: whether a spot is seen no longer depends on which other markers
happen to be near.  Such a spot is outside every predicted LED's margin, i.e. not one the
windows are for.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from navigation.vision.blob_config import Blobs
from planning.errors import InputError, ShapeError

Rect = tuple[int, int, int, int]

#: Two spots closer than this [px] in both coordinates, with equal areas, are one spot
#: seen in two windows (their centroids are equal bit for bit; the tolerance only guards
#: the comparison, real spots are pixels apart).
SAME_SPOT_PX = 1e-6


def _area(r: Sequence[int]) -> int:
    return (r[2] - r[0]) * (r[3] - r[1])


def merge_windows_unchecked(rects: Sequence[Rect]) -> list[Rect]:
    """:func:`merge_windows` without its checks (the tracker's windows are valid by
    construction).  The first pair ``i < j`` (in list order) worth merging is replaced
    by its box, appended last, and the scan restarts — the order the compiled twin
    (:func:`navigation.tracking.window_kernels._merge`) follows."""
    r = list(rects)
    merged = True
    while merged and len(r) > 1:
        merged = False
        for i in range(len(r)):
            a = r[i]
            for j in range(i + 1, len(r)):
                b = r[j]
                box = (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))
                if _area(box) <= _area(a) + _area(b):
                    r = [w for k, w in enumerate(r) if k not in (i, j)] + [box]
                    merged = True
                    break
            if merged:
                break
    return r


def merge_windows(rects: Sequence[Sequence[int]]) -> list[Rect]:
    """Windows ``[x0, y0, x1, y1)`` [px] with every two whose bounding box has no more
    pixels than both together replaced by that box, repeatedly (module docstring).

    Raises :class:`ShapeError` for a window that is not four integers and
    :class:`InputError` for an empty or inverted one."""
    out: list[Rect] = []
    for k, w in enumerate(rects):
        try:
            x0, y0, x1, y1 = w
        except (TypeError, ValueError):
            raise ShapeError(
                field=f"rects[{k}]", value=repr(w)[:60], expected="[x0, y0, x1, y1) integers"
            ) from None
        if not all(isinstance(v, (int, np.integer)) for v in (x0, y0, x1, y1)):
            raise ShapeError(
                field=f"rects[{k}]", value=repr(w)[:60], expected="[x0, y0, x1, y1) integers"
            )
        if not (x0 < x1 and y0 < y1):
            raise InputError(
                field=f"rects[{k}]", value=[x0, y0, x1, y1], expected="x0 < x1 and y0 < y1"
            )
        out.append((int(x0), int(y0), int(x1), int(y1)))
    return merge_windows_unchecked(out)


def unique_spots(blobs: Blobs) -> Blobs:
    """``blobs`` with the spots seen twice (in two overlapping windows: the same centroid
    to :data:`SAME_SPOT_PX` and the same area) kept once, the first of each in the
    centroids' (x, y) order."""
    if blobs.count < 2:
        return blobs
    c = blobs.centroids
    order = np.lexsort((c[:, 1], c[:, 0]))
    cs = c.take(order, axis=0)
    same = (np.abs(np.diff(cs, axis=0)) < SAME_SPOT_PX).all(axis=1)
    same &= np.diff(blobs.areas.take(order)) == 0
    if not same.any():
        return blobs
    keep = np.ones(order.size, bool)
    keep[1:] = ~same
    return blobs.subset(np.sort(order[keep]))


__all__ = ["SAME_SPOT_PX", "merge_windows", "merge_windows_unchecked", "unique_spots"]
