"""LED spot detection in one IR image (paper III.B.1, Fig. 8).

The paper's image-processing stage, in order: **thresholding**, **dilation** and
**erosion** (a morphological closing that completes each spot region), **labelling** of
connected components and **finding the centroid** of each.  Here the centroid is the
intensity-weighted (sub-pixel) mean over the component's above-threshold pixels with
weights ``I − background``, and blobs are rejected by area, by shape (elongation from
the weighted second moments) and when they touch the image border.

Speed: an IR image is almost all dark, so after the threshold the work is done on the
few bright pixels only.  ``cv2.findNonZero`` lists them; the binary mask is *compacted*:
rows with no bright pixel nearby are dropped, and in each remaining band of rows the
empty columns too, keeping ``2ρ + 2`` empty lines per gap (ρ the reach of the
morphology) so that morphology and 8-connectivity give exactly the components of the
full image (the image is taken to lie in a dark plane); crowded images (tens of spots,
bands spanning the image) instead get their coarse 8 × 8-cell clusters packed on shelves
(:func:`~navigation.vision.blob_canvas.pack_clusters`), equally exact.  The morphology and
``cv2.connectedComponents`` run on that small image (a few % of the pixels), and the
per-component sums (weights, first and second moments, peak) are ``np.bincount`` /
``np.maximum.at`` over the labelled bright pixels — no Python loop over pixels or blobs.
:func:`detect_blobs_pair` stacks the two images of a stereo pair and does it once.

Modules: :mod:`~navigation.vision.blob_config` (:class:`BlobConfig`, :class:`Blobs`),
:mod:`~navigation.vision.blob_canvas` (the compacted canvas),
:mod:`~navigation.vision.blob_sums` (the per-component sums) and
:mod:`~navigation.vision.windows` (the same detection inside windows around predicted
spots, the tracker's tracking mode); this one is the full-frame detector.
"""

from __future__ import annotations

import cv2
import numpy as np

from navigation.vision.blob_canvas import (
    CROWDED,
    CROWDED_ROWS,
    compact_bands,
    label_mask,
    pack_clusters,
    stacked_buffer,
)
from navigation.vision.blob_config import MORPHOLOGY, BlobConfig, Blobs, check_image
from navigation.vision.blob_sums import component_sums
from planning.errors import InputError

_DEFAULT = BlobConfig()
#: The band compaction's limits (:data:`~navigation.vision.blob_canvas.CROWDED`).
_CROWDED = CROWDED
_CROWDED_ROWS = CROWDED_ROWS
_EMPTY = Blobs.empty()
for _f in _EMPTY:
    _f.flags.writeable = False


def detect_blobs(image: np.ndarray, config: BlobConfig | None = None) -> Blobs:
    """Detect the LED spots of one IR image (paper III.B.1, Fig. 8).

    Parameters
    ----------
    image: (H, W) ``uint8`` monochrome image.
    config: thresholds and filters (:class:`BlobConfig`).

    Returns
    -------
    :class:`Blobs` — possibly empty (a dark image is a normal result).

    Raises
    ------
    ShapeError: not a 2-D ``uint8`` image.
    InputError: more than ``max_foreground_fraction`` of the pixels are above threshold
        (overexposed or saturated image).
    """
    return _detect((check_image(image),), ("image",), config)[0]


def detect_blobs_pair(
    left: np.ndarray, right: np.ndarray, config: BlobConfig | None = None
) -> tuple[Blobs, Blobs]:
    """:func:`detect_blobs` on both images of a stereo pair in one pass.

    Same result as two calls, but the labelling and the per-blob sums run once for both
    images (the bright pixels of the right image are placed below those of the left one,
    separated by empty rows), which halves the fixed per-call costs.
    """
    out = _detect(
        (check_image(left, "left"), check_image(right, "right")), ("left", "right"), config
    )
    return out[0], out[1]


def _detect(
    images: tuple[np.ndarray, ...], names: tuple[str, ...], config: BlobConfig | None
) -> list[Blobs]:
    cfg = _DEFAULT if config is None else config
    thr = int(cfg.threshold)
    pad = cfg.reach + 1
    # The images are thresholded (to zero below the threshold) into one stacked canvas,
    # image k from row starts[k], cell-aligned, ≥ 2 pad empty rows apart so that the
    # morphology and the labelling keep them apart; one findNonZero lists the bright pixels
    # of all of them, in raster order (image by image).
    cell = cfg.cell
    shapes = tuple(img.shape for img in images)
    buf, starts, offset = stacked_buffer(shapes, pad, cell)
    for img, s0 in zip(images, starts):
        H_k, W_k = img.shape
        cv2.threshold(img, thr, 255, cv2.THRESH_TOZERO, dst=buf[s0 : s0 + H_k, :W_k])
    out = [_EMPTY] * len(images)
    nz = cv2.findNonZero(buf)
    if nz is None:
        return out
    # (N, 1, 2) in OpenCV 4, (N, 2) in OpenCV 5; intp: takes and bincounts need no cast
    xs, ys_st = nz.reshape(-1, 2).T.astype(np.intp)
    # pixels of image k: [ends[k], ends[k + 1])
    ends = [0, *ys_st.searchsorted(starts[1:]).tolist(), len(ys_st)]
    for k, img in enumerate(images):
        n_k = ends[k + 1] - ends[k]
        H_k, W_k = img.shape
        if n_k > cfg.max_foreground_fraction * H_k * W_k:
            raise InputError(
                "overexposed or saturated image",
                field=names[k],
                value=f"{100.0 * n_k / (H_k * W_k):.1f}% of the pixels above threshold {thr}",
                expected=f"at most {100.0 * cfg.max_foreground_fraction:.3g}% "
                "(a dark IR image with spots)",
            )
    W = buf.shape[1]
    vals = buf.ravel().take(ys_st * W + xs)  # (flat indexing: 2-D fancy indexing is slower)

    # --- compacted mask, morphology, labelling ---------------------------------------------
    banded = compact_bands(xs, ys_st, offset, W, pad, _CROWDED_ROWS * offset)
    if banded is not None:
        cy, cx, h, w = banded
    if banded is None or h * w > _CROWDED:  # many spots: wide and tall bands
        cy, cx, h, w, _ = pack_clusters(xs, ys_st, offset, W, pad, cell, starts)
    small = np.zeros((h, w), np.uint8)
    flat = cy * w + cx
    small.ravel()[flat] = 255
    n_lab, labels = label_mask(small, cfg.morphology, cfg.kernel, cfg.connectivity)
    if n_lab <= 1:
        return out
    lab = labels.ravel().take(flat).astype(np.intp)  # intp: no cast in each bincount

    # --- per-component sums over the above-threshold pixels ------------------------------
    # (rows in the stacked canvas: the second moments do not depend on the offset, the
    # centroid rows are shifted back per image below)
    s = component_sums(lab, n_lab, xs.astype(np.float64), ys_st.astype(np.float64), vals, cfg)
    ok = s.ok
    if cfg.reject_border:
        for k, img in enumerate(images):
            lo, hi = ends[k], ends[k + 1]
            if hi == lo:
                continue
            H_k, W_k = img.shape
            y0, y1 = starts[k], starts[k] + H_k - 1
            pxs = xs[lo:hi]
            # pixels come in raster order: rows 0 and H-1 show at the ends of the list
            if ys_st[lo] == y0 or ys_st[hi - 1] == y1 or pxs.min() == 0 or pxs.max() == W_k - 1:
                pys = ys_st[lo:hi]
                edge = (pxs == 0) | (pys == y0) | (pxs == W_k - 1) | (pys == y1)
                ok[lab[lo:hi][edge]] = False
    idx = ok.nonzero()[0]
    if idx.size == 0:
        return out
    cen = np.empty((idx.size, 2))
    cen[:, 0] = s.mx[idx]
    cen[:, 1] = s.my[idx]
    fields = (cen, s.area[idx], s.peak[idx], s.flux[idx], s.elong[idx])
    # Labels follow the raster order of the canvas, image by image: image k's labels are
    # one range, ending at the largest label of its pixels.
    last = [
        int(lab[ends[k] : ends[k + 1]].max()) if ends[k + 1] > ends[k] else 0
        for k in range(len(images))
    ]
    bounds = idx.searchsorted([v + 1 for v in np.maximum.accumulate(last).tolist()])
    lo = 0
    for k, hi in enumerate(bounds.tolist()):
        if hi > lo:
            f = tuple(x[lo:hi] for x in fields)
            if starts[k]:
                f[0][:, 1] -= starts[k]
            out[k] = Blobs(*f)
        lo = hi
    return out


__all__ = [
    "MORPHOLOGY",
    "BlobConfig",
    "Blobs",
    "check_image",
    "detect_blobs",
    "detect_blobs_pair",
]
