"""Per-component sums of labelled bright pixels → spot measurements (the last stage of
:mod:`navigation.vision.blobs` and :mod:`navigation.vision.windows`).

Given every above-threshold pixel's image coordinates, gray level and component label,
:func:`component_sums` forms the intensity-weighted centroid (weights ``I − background``),
the weighted second moments (elongation ``sqrt(λ_max/λ_min)``, ``+ 1/12`` for each pixel's
own extent), area, flux and peak of every component with ``np.bincount`` /
``np.maximum.at`` — no Python loop over pixels or blobs — and the filters of
:class:`~navigation.vision.blob_config.BlobConfig` (area, elongation, peak).  The callers add
their own rejections (image border, windows' edges) and split the components per image.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from navigation.vision import blob_kernels, kernels
from navigation.vision.blob_config import BlobConfig
from planning.se3 import Array


class ComponentSums(NamedTuple):
    """Per label (``n_lab``,; label 0 is the background, never ``ok``).

    mx, my: intensity-weighted centroid [px]; area: pixel count; flux: sum of the weights;
    elong: elongation; peak: brightest gray level; ok: passed the config's filters.
    """

    mx: Array
    my: Array
    area: np.ndarray
    flux: Array
    elong: Array
    peak: np.ndarray
    ok: np.ndarray


def component_sums(
    lab: np.ndarray, n_lab: int, xf: Array, yf: Array, vals: np.ndarray, cfg: BlobConfig
) -> ComponentSums:
    """Sums over the pixels of each label: ``lab`` (N,) labels in ``[0, n_lab)``, ``xf``,
    ``yf`` (N,) float coordinates [px], ``vals`` (N,) gray levels above ``cfg.threshold``."""
    bg = float(cfg.threshold if cfg.background is None else cfg.background)
    if kernels.enabled():  # one compiled pass, the same sums in the same order
        return ComponentSums(*blob_kernels.component_sums_kernel(
            lab, n_lab, xf, yf, vals, bg, cfg.min_area, cfg.max_area,
            float(cfg.max_elongation), cfg.min_peak,
        ))  # fmt: skip
    # one cast for every bincount below (each would cast int32 labels to intp again)
    lab = lab.astype(np.intp, copy=False)
    wgt = vals - bg  # > 0 on every above-threshold pixel
    area = np.bincount(lab, minlength=n_lab)
    sw = np.bincount(lab, wgt, minlength=n_lab)
    area[0] = 0  # label 0: pixels removed by an opening
    sw[0] = 1.0
    wx = wgt * xf
    wy = wgt * yf
    inv = 1.0 / sw
    mx = np.bincount(lab, wx, minlength=n_lab)
    mx *= inv
    my = np.bincount(lab, wy, minlength=n_lab)
    my *= inv
    # Weighted second moments about the centroid; + 1/12 for the pixel's own extent
    # (added to the half trace: the eigenvalues' difference does not depend on it).
    cxx = np.bincount(lab, wx * xf, minlength=n_lab) * inv - mx * mx
    cyy = np.bincount(lab, wy * yf, minlength=n_lab) * inv - my * my
    cxy = np.bincount(lab, wx * yf, minlength=n_lab) * inv - mx * my
    half_tr = (cxx + cyy) * 0.5 + 1.0 / 12.0
    cxx -= cyy
    cxx *= 0.5
    disc = np.sqrt(cxx * cxx + cxy * cxy)
    elong = np.sqrt((half_tr + disc) / np.maximum(half_tr - disc, 1e-12))
    peak = np.zeros(n_lab, np.uint8)
    np.maximum.at(peak, lab, vals)
    ok = (area >= cfg.min_area) & (area <= cfg.max_area)
    ok &= elong <= cfg.max_elongation
    ok &= peak >= cfg.min_peak
    ok[0] = False
    return ComponentSums(mx, my, area, sw, elong, peak, ok)


__all__ = ["ComponentSums", "component_sums"]
