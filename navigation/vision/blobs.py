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
(:func:`_pack_clusters`), equally exact.  The morphology and
``cv2.connectedComponents`` run on that small image (a few % of the pixels), and the
per-component sums (weights, first and second moments, peak) are ``np.bincount`` /
``np.maximum.at`` over the labelled bright pixels — no Python loop over pixels or blobs.
:func:`detect_blobs_pair` stacks the two images of a stereo pair and does it once.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np

from planning.errors import InputError, ShapeError
from planning.se3 import Array

MORPHOLOGY = ("none", "close", "open", "open-close")


@dataclass(frozen=True)
class BlobConfig:
    """Tuning of :func:`detect_blobs`.

    Attributes
    ----------
    threshold: gray level; pixels ``> threshold`` are foreground (paper: thresholding).
        Low enough (well above the noise) that a spot's support, hence its centroid,
        does not depend on a few rim pixels.
    min_peak: a blob counts only if its brightest pixel reaches this level (detection).
    background: level subtracted from the intensities for the centroid weights
        (``None`` = ``threshold``: weights fall continuously to 0 at the spot's rim).
    morphology: ``"close"`` (the paper's dilation then erosion), ``"open"``,
        ``"open-close"`` or ``"none"``.
    kernel: side of the square structuring element [px] (odd).
    min_area, max_area: accepted number of above-threshold pixels per blob [px].
    max_elongation: largest accepted ``sqrt(λ_max / λ_min)`` of the weighted second
        moments (a round spot ≈ 1; a streak ≫ 1).
    reject_border: drop blobs touching the image border (their centroid is biased).
    max_foreground_fraction: above this fraction of foreground pixels the image is
        refused (overexposed / not an IR marker image).
    connectivity: 8 or 4.
    """

    threshold: int = 30
    min_peak: int = 50
    background: float | None = None
    morphology: str = "close"
    kernel: int = 3
    min_area: int = 3
    max_area: int = 2500
    max_elongation: float = 3.0
    reject_border: bool = True
    max_foreground_fraction: float = 0.05
    connectivity: int = 8

    def __post_init__(self) -> None:
        if not (isinstance(self.threshold, (int, np.integer)) and 0 <= self.threshold < 255):
            raise InputError(
                field="threshold", value=self.threshold, expected="an integer 0..254 (gray level)"
            )
        if not (isinstance(self.min_peak, (int, np.integer)) and 0 <= self.min_peak <= 255):
            raise InputError(
                field="min_peak", value=self.min_peak, expected="an integer 0..255 (gray level)"
            )
        if self.background is not None and not (0.0 <= self.background <= self.threshold):
            raise InputError(
                field="background",
                value=self.background,
                expected=f"None or a level in [0, threshold={self.threshold}]",
            )
        if self.morphology not in MORPHOLOGY:
            raise InputError(
                field="morphology", value=self.morphology, expected=f"one of {MORPHOLOGY}"
            )
        if not (
            isinstance(self.kernel, (int, np.integer)) and self.kernel >= 1 and self.kernel % 2
        ):
            raise InputError(field="kernel", value=self.kernel, expected="an odd integer ≥ 1 [px]")
        if not (1 <= self.min_area <= self.max_area):
            raise InputError(
                field="min_area",
                value=(self.min_area, self.max_area),
                expected="1 ≤ min_area ≤ max_area [px]",
            )
        if not self.max_elongation >= 1.0:
            raise InputError(field="max_elongation", value=self.max_elongation, expected="≥ 1")
        if not (0.0 < self.max_foreground_fraction <= 1.0):
            raise InputError(
                field="max_foreground_fraction",
                value=self.max_foreground_fraction,
                expected="a fraction in (0, 1]",
            )
        if self.connectivity not in (4, 8):
            raise InputError(field="connectivity", value=self.connectivity, expected="4 or 8")

    @property
    def reach(self) -> int:
        """How far [px] the morphology looks from a pixel (sum of the operations' radii)."""
        ops = {"none": 0, "close": 2, "open": 2, "open-close": 4}[self.morphology]
        return ops * (self.kernel // 2)


class Blobs(NamedTuple):
    """Blobs found in one image, in raster order of their first pixel.

    centroids: (N, 2) intensity-weighted centroids ``(x, y)`` [px], pixel centres at integers.
    areas: (N,) number of above-threshold pixels.
    peak: (N,) brightest gray level (255 = saturated).
    flux: (N,) sum of the weights ``I − background``.
    elongation: (N,) ``sqrt(λ_max / λ_min)`` of the weighted second moments.
    """

    centroids: Array
    areas: np.ndarray
    peak: np.ndarray
    flux: Array
    elongation: Array

    @property
    def count(self) -> int:
        """Number of blobs (``len(blobs)`` is the number of fields, as for any NamedTuple)."""
        return int(self.centroids.shape[0])

    def subset(self, index: np.ndarray) -> Blobs:
        """The blobs selected by a boolean mask or an index array."""
        return Blobs(*(np.asarray(f)[index] for f in self))

    @staticmethod
    def empty() -> Blobs:
        return Blobs(
            np.zeros((0, 2)),
            np.zeros(0, np.int64),
            np.zeros(0, np.uint8),
            np.zeros(0),
            np.zeros(0),
        )


_DEFAULT = BlobConfig()
#: Above this band-canvas size [px], or this fraction of kept rows, the band compaction
#: gives way to cluster packing (which costs more calls but packs crowded images better).
_CROWDED = 60000
_CROWDED_ROWS = 0.5
_EMPTY = Blobs.empty()
for _f in _EMPTY:
    _f.flags.writeable = False
#: Morphology treats the pixels outside the image as dark (for erosion too).
_DARK_BORDER = {"borderType": cv2.BORDER_CONSTANT, "borderValue": 0}
_KERNELS: dict[int, np.ndarray] = {}
#: Per-thread threshold buffers, by image shape: a fresh 300 kB mask per image would be
#: mapped and page-faulted by the allocator on every frame, which costs more than the
#: threshold itself.
_BUFFERS = threading.local()


def _mask_buffer(shape: tuple[int, int]) -> np.ndarray:
    bufs = getattr(_BUFFERS, "masks", None)
    if bufs is None:
        bufs = _BUFFERS.masks = {}
    buf = bufs.get(shape)
    if buf is None:
        buf = bufs[shape] = np.empty(shape, np.uint8)
    return buf


def _window(pad: int) -> np.ndarray:
    k = _KERNELS.get(-pad)
    if k is None:
        k = _KERNELS[-pad] = np.ones(2 * pad + 1, np.int64)
    return k


def _row_kernel(pad: int) -> np.ndarray:
    k = _KERNELS.get(1000 + pad)
    if k is None:
        k = _KERNELS[1000 + pad] = np.ones((1, 2 * pad + 1), np.uint8)
    return k


def _kernel(size: int) -> np.ndarray:
    k = _KERNELS.get(size)
    if k is None:
        k = _KERNELS[size] = np.ones((size, size), np.uint8)
    return k


def check_image(image: object, name: str = "image") -> np.ndarray:
    """Validate a single-channel 8-bit image (raises :class:`ShapeError` naming ``name``)."""
    if not isinstance(image, np.ndarray):
        raise ShapeError(field=name, value=type(image).__name__, expected="a (H, W) uint8 array")
    if image.ndim != 2:
        got = f"shape {image.shape}" + (f" ({image.shape[2]} channels)" if image.ndim == 3 else "")
        raise ShapeError(field=name, value=got, expected="a 2-D (H, W) single-channel image")
    if image.dtype != np.uint8:
        raise ShapeError(field=name, value=f"dtype {image.dtype}", expected="dtype uint8")
    if image.shape[0] < 1 or image.shape[1] < 1:
        raise ShapeError(field=name, value=f"shape {image.shape}", expected="a non-empty image")
    return image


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


def _compact(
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
    :func:`_pack_clusters`).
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
    kept = cv2.dilate(cols, _row_kernel(pad))[:, pad : pad + Wv]  # kept[b, u]
    ccs = cv2.integral(kept)  # (n_bands + 1, Wv + 1)
    ccs = ccs[1:] - ccs[:-1]  # per band: number of kept columns before u
    cx = ccs.take(b * (Wv + 1) + (xs + pad))
    return cy, cx, int(cs[-1]), int(ccs[:, -1].max())


def _pack_clusters(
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


def _stacked_buffer(shapes: tuple[tuple[int, int], ...], pad: int, cell: int) -> tuple:
    """The thread's threshold canvas for images of these shapes, stacked (see
    :func:`_detect`): ``(buffer, first rows, total rows)``.  Rows and columns outside the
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
    cell = max(8, 1 << max(0, (2 * cfg.reach - 1).bit_length()))  # ≥ 2 ρ, a power of 2
    shapes = tuple(img.shape for img in images)
    buf, starts, offset = _stacked_buffer(shapes, pad, cell)
    for img, s0 in zip(images, starts):
        H_k, W_k = img.shape
        cv2.threshold(img, thr, 255, cv2.THRESH_TOZERO, dst=buf[s0 : s0 + H_k, :W_k])
    out = [_EMPTY] * len(images)
    nz = cv2.findNonZero(buf)
    if nz is None:
        return out
    xs, ys_st = nz.reshape(-1, 2).T.copy()  # (N, 1, 2) in OpenCV 4, (N, 2) in OpenCV 5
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
    banded = _compact(xs, ys_st, offset, W, pad, _CROWDED_ROWS * offset)
    if banded is not None:
        cy, cx, h, w = banded
    if banded is None or h * w > _CROWDED:  # many spots: wide and tall bands
        cy, cx, h, w, _ = _pack_clusters(xs, ys_st, offset, W, pad, cell, starts)
    small = np.zeros((h, w), np.uint8)
    flat = cy * w + cx
    small.ravel()[flat] = 255
    if cfg.morphology != "none" and cfg.kernel > 1:
        kern = _kernel(cfg.kernel)
        if cfg.morphology in ("open", "open-close"):
            small = cv2.morphologyEx(small, cv2.MORPH_OPEN, kern, **_DARK_BORDER)
        if cfg.morphology in ("close", "open-close"):
            small = cv2.morphologyEx(small, cv2.MORPH_CLOSE, kern, **_DARK_BORDER)
    n_lab, labels = cv2.connectedComponents(small, connectivity=cfg.connectivity)
    if n_lab <= 1:
        return out
    lab = labels.ravel().take(flat)

    # --- per-component sums over the above-threshold pixels ------------------------------
    # (rows in the stacked canvas: the second moments do not depend on the offset, the
    # centroid rows are shifted back per image below)
    bg = float(thr if cfg.background is None else cfg.background)
    wgt = vals - bg  # > 0 on every above-threshold pixel
    xf = xs.astype(np.float64)
    yf = ys_st.astype(np.float64)
    area = np.bincount(lab, minlength=n_lab)
    sw = np.bincount(lab, wgt, minlength=n_lab)
    area[0] = 0  # label 0: pixels removed by an opening
    sw[0] = 1.0
    wx = wgt * xf
    wy = wgt * yf
    inv = 1.0 / sw
    mx = np.bincount(lab, wx, minlength=n_lab) * inv
    my = np.bincount(lab, wy, minlength=n_lab) * inv
    # Weighted second moments about the centroid; + 1/12 for the pixel's own extent.
    cxx = np.bincount(lab, wx * xf, minlength=n_lab) * inv - mx * mx + 1.0 / 12.0
    cyy = np.bincount(lab, wy * yf, minlength=n_lab) * inv - my * my + 1.0 / 12.0
    cxy = np.bincount(lab, wx * yf, minlength=n_lab) * inv - mx * my
    half_tr = 0.5 * (cxx + cyy)
    disc = np.sqrt(0.25 * (cxx - cyy) ** 2 + cxy * cxy)
    elong = np.sqrt((half_tr + disc) / np.maximum(half_tr - disc, 1e-12))
    peak = np.zeros(n_lab, np.uint8)
    np.maximum.at(peak, lab, vals)
    ok = (
        (area >= cfg.min_area)
        & (area <= cfg.max_area)
        & (elong <= cfg.max_elongation)
        & (peak >= cfg.min_peak)
    )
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
    ok[0] = False
    idx = ok.nonzero()[0]
    if idx.size == 0:
        return out
    cen = np.empty((idx.size, 2))
    cen[:, 0] = mx[idx]
    cen[:, 1] = my[idx]
    fields = (cen, area[idx], peak[idx], sw[idx], elong[idx])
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
