"""The compacted canvas of the spot detector (:mod:`navigation.vision.blobs`).

An IR image is almost all dark: after the threshold, the morphology and the labelling run
on a small canvas that holds only the bright pixels and enough dark space around them to
give exactly the components of the full image (the image taken to lie in a dark plane).
:func:`compact_bands` drops the empty rows, and in each band of rows the empty columns,
keeping ``2ρ + 2`` empty lines per gap (ρ the reach of the morphology);
:func:`pack_clusters` packs the coarse 8 × 8-cell clusters of crowded images on shelves,
equally exact.  :func:`stacked_buffer` is the thread's threshold canvas of a stereo pair
(both images stacked), :func:`kernel` / :func:`row_kernel` the cached structuring
elements.
"""

from __future__ import annotations

import threading

import cv2
import numpy as np

#: Morphology treats the pixels outside the image as dark (for erosion too).
DARK_BORDER = {"borderType": cv2.BORDER_CONSTANT, "borderValue": 0}
_KERNELS: dict[int, np.ndarray] = {}
#: Above this band-canvas size [px], or this fraction of kept rows, the band compaction
#: gives way to cluster packing (which costs more calls but packs crowded images better).
CROWDED = 60000
CROWDED_ROWS = 0.5
#: Per-thread threshold buffers, by image shapes: a fresh 600 kB canvas per pair would be
#: mapped and page-faulted by the allocator on every frame, which costs more than the
#: threshold itself.
_BUFFERS = threading.local()


def row_kernel(pad: int) -> np.ndarray:
    """A cached ``1 × (2 pad + 1)`` structuring element."""
    k = _KERNELS.get(1000 + pad)
    if k is None:
        k = _KERNELS[1000 + pad] = np.ones((1, 2 * pad + 1), np.uint8)
    return k


def kernel(size: int) -> np.ndarray:
    """A cached ``size × size`` square structuring element."""
    k = _KERNELS.get(size)
    if k is None:
        k = _KERNELS[size] = np.ones((size, size), np.uint8)
    return k


def label_mask(mask: np.ndarray, morphology: str, size: int, connectivity: int) -> tuple:
    """Morphology (``none`` / ``open`` / ``close`` / ``open-close`` with a ``size`` disc) then
    connected components of the binary ``mask`` (uint8, 255 = bright): ``(n_labels, labels)``
    as :func:`cv2.connectedComponents` gives them.  The one labelling of the full-frame and
    the windowed detectors."""
    if morphology != "none" and size > 1:
        kern = kernel(size)
        if morphology in ("open", "open-close"):
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kern, **DARK_BORDER)
        if morphology in ("close", "open-close"):
            mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, kern, **DARK_BORDER)
    return cv2.connectedComponents(mask, connectivity=connectivity)


def compact_bands(
    xs: np.ndarray,
    ys: np.ndarray,
    H: int,
    W: int,
    pad: int,
    max_rows: float,
) -> tuple | None:
    """Compacted coordinates of the bright pixels of a (stacked) image, band by band.

    The image lies in a dark plane: virtual row ``v = y + pad``, column ``u = x + pad``.
    Rows with no bright pixel within ``±pad`` are dropped (every empty gap shrinks to
    ``2 pad`` rows); the kept rows form *bands* (runs of consecutive kept rows), and in
    each band the columns with no bright pixel of the band within ``±pad`` are dropped
    too, each band starting at column 0.  Bright pixels of different bands stay
    ``≥ 2 pad`` rows apart, so 8-connectivity and any morphology of reach ``< pad``
    give exactly the components of the full image (in the same raster order).
    ``cv2.integral`` of one-row images gives the running sums.  Returns ``(cy, cx, h, w)``,
    or ``None`` when more than ``max_rows`` rows are kept (a crowded image: see
    :func:`pack_clusters`).
    """
    occ = np.bincount(ys, minlength=H)
    occ8 = np.zeros(H + 4 * pad, np.uint8)
    np.greater(occ, 0, out=occ8[2 * pad : 2 * pad + H].view(bool))
    run = cv2.integral(occ8[None, :])[1]
    keep = (run[2 * pad + 1 :] - run[: -2 * pad - 1]) > 0  # keep[v]: occupied within ±pad
    k8 = keep.view(np.uint8)
    cs = cv2.integral(k8[None, :])[1]  # cs[v] = number of kept rows before v
    if cs[-1] > max_rows:
        return None
    starts = np.empty_like(k8)  # first row of each band
    starts[0] = k8[0]
    np.greater(k8[1:], k8[:-1], out=starts[1:])
    band = cv2.integral(starts[None, :])[1][1:] - 1
    n_bands = int(band[-1]) + 1
    v = ys + pad
    cy = cs.take(v)
    b = band.take(v)
    Wv = W + 2 * pad
    stride = Wv + 2 * pad
    cols = np.zeros((n_bands, stride), np.uint8)
    cols.put(b * stride + (xs + 2 * pad), 1)
    kept = cv2.dilate(cols, row_kernel(pad))[:, pad : pad + Wv]  # kept[b, u]
    ccs = cv2.integral(kept)  # (n_bands + 1, Wv + 1)
    ccs = ccs[1:] - ccs[:-1]  # per band: number of kept columns before u
    cx = ccs.take(b * (Wv + 1) + (xs + pad))
    return cy, cx, int(cs[-1]), int(ccs[:, -1].max())


def pack_clusters(
    xs: np.ndarray, ys: np.ndarray, H: int, W: int, pad: int, cell: int, starts: list[int]
) -> tuple:
    """Compacted coordinates for crowded images: coarse clusters packed on shelves.

    Bright pixels are grouped by the 8-connected components of a ``cell × cell`` coarse
    grid; pixels of different groups are more than ``cell`` apart, so the groups are
    independent for any morphology of reach ``≤ cell / 2``.  Each group's box (its cells,
    plus ``pad`` dark pixels around) is copied to a canvas, boxes packed on shelves
    (tallest first), image by image (``starts``: first virtual row of each image, a
    multiple of ``cell``, images one empty cell apart).  Returns
    ``(cy, cx, h, w, first_rows)`` with the canvas row where each image's boxes start.
    """
    shift = cell.bit_length() - 1
    gx = xs >> shift
    gy = ys >> shift
    Wc = (W >> shift) + 1
    Hc = (H >> shift) + 1
    flat = gy * Wc + gx
    grid = np.zeros((Hc, Wc), np.uint8)
    grid.put(flat, 1)
    n_cl, cl_lab, stats, _ = cv2.connectedComponentsWithStats(grid, connectivity=8)
    cl = cl_lab.take(flat)
    bx0 = stats[:, 0] * cell - pad
    by0 = stats[:, 1] * cell - pad
    bw = stats[:, 2] * cell + 2 * pad
    bh = stats[:, 3] * cell + 2 * pad
    owner = np.searchsorted(np.asarray(starts) >> shift, stats[:, 1], side="right") - 1
    dx = np.zeros(n_cl, np.int64)
    dy = np.zeros(n_cl, np.int64)
    width = 0
    top = 0
    first_rows = []
    for k in range(len(starts)):
        ids = np.flatnonzero(owner == k)
        ids = ids[ids > 0]  # label 0: the empty coarse cells
        first_rows.append(top)
        if ids.size == 0:
            continue
        ids = ids[np.argsort(-bh[ids], kind="stable")]
        w = bw[ids]
        h = bh[ids]
        shelf_w = max(int(w.max()), int(np.sqrt(float((w * h).sum())) * 1.2))
        start = np.cumsum(w) - w
        shelf = start // shelf_w
        xo = start - shelf * shelf_w
        shelf_h = h[np.searchsorted(shelf, np.arange(int(shelf[-1]) + 1))]  # tallest first
        yo = np.cumsum(shelf_h) - shelf_h
        dx[ids] = xo - bx0[ids]
        dy[ids] = yo[shelf] + top - by0[ids]
        width = max(width, int((xo + w).max()))
        top += int(shelf_h.sum())
    return ys + dy.take(cl), xs + dx.take(cl), top, width, first_rows


def stacked_buffer(shapes: tuple[tuple[int, int], ...], pad: int, cell: int) -> tuple:
    """The thread's threshold canvas for images of these shapes, stacked (see
    :func:`navigation.vision.blobs.detect_blobs_pair`): ``(buffer, first rows, total rows)``.  Rows and columns outside the
    images are zero, and stay so: every call writes exactly the images' areas."""
    key = (shapes, pad, cell)
    bufs = getattr(_BUFFERS, "stacks", None)
    if bufs is None:
        bufs = _BUFFERS.stacks = {}
    hit = bufs.get(key)
    if hit is None:
        starts = []
        offset = 0
        for H_k, _ in shapes:
            starts.append(offset)
            offset += -(-(H_k + 2 * pad) // cell) * cell + cell  # next image: cell-aligned
        W = max(w for _, w in shapes)
        hit = bufs[key] = (np.zeros((offset, W), np.uint8), starts, offset)
    return hit


__all__ = [
    "CROWDED",
    "CROWDED_ROWS",
    "DARK_BORDER",
    "compact_bands",
    "kernel",
    "pack_clusters",
    "row_kernel",
    "stacked_buffer",
]
