"""LED spot detection inside windows (regions of interest) of a stereo pair.

Commercial optical trackers do not search the whole image once they track a marker: they
threshold, label and measure only in small windows around the predicted image positions
of its LEDs, and search the full frame when a marker is lost (and now and then, to see new
markers).  This is that detector; the prediction and the fallback are the tracker's
(:mod:`navigation.tracking.windowed`).

Exactness.  Inside a window the detection is the full-frame one
(:func:`navigation.vision.blobs.detect_blobs_pair`: threshold, morphology, 8-connected
labelling, intensity-weighted moments of :mod:`navigation.vision.blob_sums`), on the
window's pixels with the outside taken as dark.  A spot whose pixels all lie at least
``ρ + 1`` pixels inside its window (ρ the reach of the morphology,
:attr:`BlobConfig.reach`) has exactly its full-frame pixels and labels, hence the same
centroid (to float rounding: the full frame sums in stacked-canvas rows); a spot closer to
a window edge that is not the image border is *cut* and dropped — its window was too small,
which the tracker treats as a loss.  Windows are merged until they are more than ``ρ + 1``
apart (:func:`merge_windows`), so a spot is never split between two of them.  Spots outside
every window are not seen at all (stray reflections, markers not tracked).

Speed.  The windows' pixels are thresholded straight into one canvas (the windows side
by side, ``ρ + 1`` dark columns apart), whose bright pixels are compacted as the full
frame's (:func:`~navigation.vision.blob_canvas.compact_bands`) so that the morphology and
the labelling run on a few hundred pixels, and the per-component sums once for both
images.  Thresholding and listing the bright pixels — the full frame's per-pixel cost —
shrink to the windows' area.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence

import cv2
import numpy as np

from navigation.vision import blob_kernels, kernels
from navigation.vision.blob_canvas import (
    CROWDED,
    compact_bands,
    label_mask,
    pack_clusters,
)
from navigation.vision.blob_config import BlobConfig, Blobs, check_image
from navigation.vision.blob_sums import ComponentSums, component_sums
from planning.errors import InputError, ShapeError
from planning.se3 import Array

_DEFAULT = BlobConfig()
#: Above this band-canvas size [px] the canvas is packed in clusters
#: (:data:`~navigation.vision.blob_canvas.CROWDED`).
_CROWDED = CROWDED


Rect = tuple[int, int, int, int]


def merge_windows(rects: Sequence[Rect], separation: int) -> list[Rect]:
    """Windows ``[x0, y0, x1, y1)`` [px] merged until any two are more than ``separation``
    pixels apart: two windows closer than that are replaced by their bounding box
    (repeatedly).  Plain Python: a frame has a few windows per image."""
    r = list(rects)
    merged = True
    while merged and len(r) > 1:
        merged = False
        for i in range(len(r)):
            a = r[i]
            for j in range(i + 1, len(r)):
                b = r[j]
                if (
                    a[0] < b[2] + separation
                    and b[0] < a[2] + separation
                    and a[1] < b[3] + separation
                    and b[1] < a[3] + separation
                ):
                    box = (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))
                    r = [w for k, w in enumerate(r) if k not in (i, j)] + [box]
                    merged = True
                    break
            if merged:
                break
    return r  # type: ignore[return-value]


def clip_windows(
    boxes: Array | Sequence[Sequence[float]], image_size: tuple[int, int], separation: int
) -> list[Rect]:
    """Float boxes (n, 4) ``[x_min, y_min, x_max, y_max]`` [px, pixel centres at integers]
    → the integer windows ``[x0, y0, x1, y1)`` covering them, clipped to the image
    ``(W, H)`` (empty ones dropped, non-finite boxes too) and merged
    (:func:`merge_windows`)."""
    W, H = image_size
    out = []
    rows = boxes.tolist() if isinstance(boxes, np.ndarray) else boxes
    for x_min, y_min, x_max, y_max in rows:
        if not (
            math.isfinite(x_min)
            and math.isfinite(y_min)
            and math.isfinite(x_max)
            and math.isfinite(y_max)
        ):
            continue
        x0 = min(max(math.floor(x_min), 0), W)
        y0 = min(max(math.floor(y_min), 0), H)
        x1 = min(max(math.ceil(x_max) + 1, 0), W)
        y1 = min(max(math.ceil(y_max) + 1, 0), H)
        if x1 > x0 and y1 > y0:
            out.append((x0, y0, x1, y1))
    return merge_windows(out, separation)


def _check_rects(rects: object, shape: tuple[int, int], name: str) -> list[Rect]:
    try:
        r = list(rects)  # type: ignore[call-overload]
        for w in r:
            x0, y0, x1, y1 = w
            if not all(isinstance(v, (int, np.integer)) for v in w):
                raise TypeError
    except (TypeError, ValueError):
        raise ShapeError(
            field=name, value=repr(rects)[:60], expected="a sequence of [x0, y0, x1, y1) windows"
        ) from None
    H, W = shape
    for x0, y0, x1, y1 in r:
        if not (0 <= x0 < x1 <= W and 0 <= y0 < y1 <= H):
            raise InputError(
                field=name,
                value=[x0, y0, x1, y1],
                expected=f"non-empty [x0, y0, x1, y1) windows inside the {W}×{H} image",
            )
    return r


def detect_blobs_windows(
    left: np.ndarray,
    right: np.ndarray,
    windows: tuple[Sequence[Rect], Sequence[Rect]],
    config: BlobConfig | None = None,
) -> tuple[Blobs, Blobs]:
    """The spots of a stereo pair inside ``windows`` = (left windows, right windows), each
    a sequence of ``[x0, y0, x1, y1)`` [px] inside its image, apart from each other (use
    :func:`clip_windows`).  Same filters and measurements as
    :func:`navigation.vision.blobs.detect_blobs_pair`; spots cut by a window edge are
    dropped (module docstring).  The blobs come in no particular order.

    Raises :class:`ShapeError` for a malformed image or window array and
    :class:`InputError` for a window outside its image."""
    cfg = _DEFAULT if config is None else config
    images = (check_image(left, "left"), check_image(right, "right"))
    rl = _check_rects(windows[0], images[0].shape, "windows[0]")
    rr = _check_rects(windows[1], images[1].shape, "windows[1]")
    return detect_in_windows(images[0], images[1], rl, rr, cfg)


def detect_in_windows(
    left: np.ndarray, right: np.ndarray, rl: list[Rect], rr: list[Rect], cfg: BlobConfig
) -> tuple[Blobs, Blobs]:
    """:func:`detect_blobs_windows` without its checks (the tracker's windows come from
    :func:`clip_windows`: valid by construction)."""
    rects = rl + rr
    if not rects:
        return _EMPTY, _EMPTY
    if kernels.enabled():  # the compiled kernel: the same spots (kernels module docstring)
        cen, area, peak, flux, elong, k = blob_kernels.window_blobs(
            left, right, np.array(rects, dtype=np.int64), len(rl), cfg
        )
        return (
            Blobs(cen[:k], area[:k], peak[:k], flux[:k], elong[:k]),
            Blobs(cen[k:], area[k:], peak[k:], flux[k:], elong[k:]),
        )
    thr = int(cfg.threshold)
    pad = cfg.reach + 1
    trim = 1 if cfg.reject_border else 0
    # the windows side by side, pad dark columns apart, in the thread's reused canvas
    n_left = len(rl)
    Wc = pad * (len(rects) - 1)
    Hc = 0
    for x0, y0, x1, y1 in rects:
        Wc += x1 - x0
        Hc = max(Hc, y1 - y0)
    canvas = _canvas(Hc, Wc)
    # per window: first canvas column; offsets to image coordinates; the accepted zone
    # (a window's edge strip is excluded where it is not the image border, where a spot is
    # cut; at the image border its outer row/column, as the full frame's border test)
    table = []
    c = 0
    for i, (x0, y0, x1, y1) in enumerate(rects):
        img = left if i < n_left else right
        H, W = img.shape
        w, h = x1 - x0, y1 - y0
        cv2.threshold(img[y0:y1, x0:x1], thr, 255, cv2.THRESH_TOZERO, dst=canvas[:h, c : c + w])
        lx = pad if x0 > 0 else trim
        ly = pad if y0 > 0 else trim
        hx = pad if x1 < W else trim
        hy = pad if y1 < H else trim
        table.append((c, x0 - c, y0, c + lx, w - 1 - hx - lx, ly, h - 1 - hy - ly))
        c += w + pad
    nz = cv2.findNonZero(canvas)
    if nz is None:
        return _EMPTY, _EMPTY
    xs, ys = nz.reshape(-1, 2).T.astype(np.intp)  # intp: takes and bincounts need no cast
    vals = canvas.ravel().take(ys * Wc + xs)
    # the canvas is mostly dark too: compacted as the full frame's (exact, see there),
    # crowded canvases (many markers and strays) by packing clusters
    # (the windows lie side by side: most of the canvas's rows hold a spot, the bands'
    # size alone says when they are crowded)
    cy, cx, hs, ws = compact_bands(xs, ys, Hc, Wc, pad, np.inf)
    if hs * ws > _CROWDED:
        cy, cx, hs, ws, _ = pack_clusters(xs, ys, Hc, Wc, pad, cfg.cell, [0])
    mask = np.zeros((hs, ws), np.uint8)
    small = cy * ws + cx
    mask.ravel()[small] = 255
    n_lab, labels = label_mask(mask, cfg.morphology, cfg.kernel, cfg.connectivity)
    if n_lab <= 1:
        return _EMPTY, _EMPTY
    lab = labels.ravel().take(small).astype(np.intp)  # intp: no cast in each bincount
    tab = np.array(table, dtype=np.int64)
    row = tab.take(np.searchsorted(tab[:, 0], xs, side="right") - 1, axis=0)  # (N, 7)
    s = component_sums(
        lab, n_lab, (xs + row[:, 1]).astype(np.float64), (ys + row[:, 2]).astype(np.float64),
        vals, cfg,
    )  # fmt: skip
    ok = s.ok
    # outside the accepted zone: x − lo as unsigned above its span (both sides at once)
    bad = ((xs - row[:, 3]).view(np.uint64) > row[:, 4].view(np.uint64)) | (
        (ys - row[:, 5]).view(np.uint64) > row[:, 6].view(np.uint64)
    )
    ok[lab.compress(bad)] = False
    # the left windows' columns come first: a label is the right image's past them
    split = tab[n_left, 0] if n_left < len(rects) else Wc
    on_right = np.zeros(n_lab, bool)
    on_right[lab] = xs >= split
    return _subset(s, ok & ~on_right), _subset(s, ok & on_right)


def _subset(s: ComponentSums, sel: np.ndarray) -> Blobs:
    idx = sel.nonzero()[0]
    if idx.size == 0:
        return _EMPTY
    cen = np.empty((idx.size, 2))
    cen[:, 0] = s.mx.take(idx)
    cen[:, 1] = s.my.take(idx)
    return Blobs(cen, s.area.take(idx), s.peak.take(idx), s.flux.take(idx), s.elong.take(idx))


def _canvas(h: int, w: int) -> np.ndarray:
    """A zeroed (h, w) ``uint8`` view of the thread's reused canvas (a fresh array per
    frame is mapped and page-faulted by the allocator; zeroing a reused one is cheaper)."""
    buf = getattr(_CANVAS, "buf", None)
    if buf is None or buf.size < h * w:
        buf = _CANVAS.buf = np.zeros(max(h * w, 1 << 16), np.uint8)
    out = buf[: h * w].reshape(h, w)
    out.fill(0)
    return out


_CANVAS = threading.local()
_EMPTY = Blobs.empty()
for _f in _EMPTY:
    _f.flags.writeable = False


__all__ = ["Rect", "clip_windows", "detect_blobs_windows", "detect_in_windows", "merge_windows"]
