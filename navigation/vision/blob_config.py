"""The LED spot detector's tuning and result (:mod:`navigation.vision.blobs`,
:mod:`navigation.vision.windows`): :class:`BlobConfig` (threshold, morphology, filters),
:class:`Blobs` (the spots of one image: centroids, areas, peaks, fluxes, elongations) and
:func:`check_image` (a single-channel 8-bit image or a :class:`ShapeError`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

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

    @property
    def cell(self) -> int:
        """The coarse cell [px] of the crowded canvases' cluster packing: ≥ 2ρ (ρ the
        :attr:`reach`), a power of 2, at least 8."""
        return max(8, 1 << max(0, (2 * self.reach - 1).bit_length()))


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


__all__ = ["MORPHOLOGY", "BlobConfig", "Blobs", "check_image"]
