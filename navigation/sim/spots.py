"""LED and stray-reflection spots of the simulated IR camera, as sparse pixel signals.

The optics half of :mod:`navigation.sim.camera` (the sensor half is :mod:`navigation.sim.sensor`):

* :func:`led_spots` — where an LED images in one camera and how: its spot centre [px], a
  Gaussian ``σ² = σ_optics² + (f r_led / Z)²`` [px], a flux ``∝ cos(θ)^p / range²`` [gray
  levels · px²], drawn only in front, inside the emission cone and near the image;
* :func:`round_spots` — isotropic Gaussians integrated over each pixel's area (separable
  ``erf``), each in a window of ±4σ (at most ±20 px) around its centre;
* :func:`stray_spots` — random anisotropic spots anywhere in the image (reflections);
* :func:`merge` — the sum of two sparse signals.

A sparse signal is ``(flat, val)``: sorted unique flat pixel indices ``y·width + x`` and the
signal there [gray levels]; every pixel not listed is 0.  Contributions to a pixel are summed
in the order the spots are given (``np.bincount``), so the values are bit-identical to
accumulating the same spots into a full-frame array.  Units: m, px, gray levels.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import ndtr

from navigation.sim.camera_config import SimCameraConfig
from navigation.vision.camera import PinholeCamera
from planning.se3 import Array

#: A sparse signal: (flat pixel indices (K,) intp, sorted and unique; values (K,) [gray levels]).
Sparse = tuple[np.ndarray, Array]


def empty() -> Sparse:
    """A signal with no lit pixel."""
    return np.zeros(0, np.intp), np.zeros(0)


def led_spots(
    cam: PinholeCamera,
    config: SimCameraConfig,
    p: Array,
    n: Array | None,
    hidden: np.ndarray,
) -> tuple[Array, np.ndarray, Array, Array]:
    """``(px, drawn, sigma, flux)`` of LEDs at ``p`` (N, 3) [m] with emission normals ``n``
    (N, 3) (None = omnidirectional), both in ``cam``'s own frame.

    px: (N, 2) spot centres [px] (distorted); drawn: (N,) in front, facing the camera, not
    ``hidden`` and the spot (±3σ) overlaps the image; sigma: (N,) [px]; flux: (N,) [gray
    levels · px²].
    """
    z = p[:, 2]
    rng_ = np.linalg.norm(p, axis=1)
    front = z > 1e-3
    px = cam.project(p, allow_behind=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        if n is None:
            cos_t = np.ones(p.shape[0])
        else:
            cos_t = -(n * p).sum(axis=1) / (np.linalg.norm(n, axis=1) * rng_)
    facing = cos_t >= math.cos(math.radians(config.emission_half_angle_deg))
    zs = np.where(front, z, 1.0)
    sigma = np.sqrt(config.optics_sigma_px**2 + (cam.fx * config.led_radius_m / zs) ** 2)
    drawn = front & facing & ~hidden & near_image(px, cam, 3.0 * sigma)
    flux = config.led_flux_1m * np.clip(cos_t, 0.0, 1.0) ** config.emission_exponent
    flux = flux / np.where(front, rng_, 1.0) ** 2
    return px, drawn, sigma, flux


def near_image(px: Array, cam: PinholeCamera, margin: Array) -> np.ndarray:
    """Spots whose centre is inside the image or within ``margin`` [px] of it."""
    with np.errstate(invalid="ignore"):
        return (
            (px[:, 0] >= -0.5 - margin)
            & (px[:, 0] <= cam.width - 0.5 + margin)
            & (px[:, 1] >= -0.5 - margin)
            & (px[:, 1] <= cam.height - 0.5 + margin)
        )


def round_spots(width: int, height: int, centers: Array, sigmas: Array, fluxes: Array) -> Sparse:
    """Pixel-integrated isotropic Gaussians: centres (M, 2) [px], σ (M,) [px], integrated
    fluxes (M,) [gray levels · px²]; each drawn in a window of ±ceil(4 σ_max) px (≤ 20)."""
    if centers.shape[0] == 0:
        return empty()
    h = int(min(math.ceil(4.0 * float(sigmas.max())), 20))
    k = np.arange(-h, h + 1, dtype=np.float64)
    u, v = centers[:, 0], centers[:, 1]
    xs = np.round(u)[:, None] + k[None, :]
    ys = np.round(v)[:, None] + k[None, :]
    sg = sigmas[:, None]
    gx = ndtr((xs + 0.5 - u[:, None]) / sg) - ndtr((xs - 0.5 - u[:, None]) / sg)
    gy = ndtr((ys + 0.5 - v[:, None]) / sg) - ndtr((ys - 0.5 - v[:, None]) / sg)
    val = fluxes[:, None, None] * gy[:, :, None] * gx[:, None, :]
    X = np.broadcast_to(xs[:, None, :], val.shape)
    Y = np.broadcast_to(ys[:, :, None], val.shape)
    return _sparse(width, height, X, Y, val)


def stray_spots(
    rng: np.random.Generator, width: int, height: int, count: int, config: SimCameraConfig
) -> Sparse:
    """``count`` random reflections: anisotropic Gaussian spots (σ, elongation and peak drawn
    from the ``stray_*`` ranges of ``config``) anywhere in the image."""
    if count <= 0:
        return empty()
    u = rng.uniform(4.0, width - 5.0, count)
    v = rng.uniform(4.0, height - 5.0, count)
    s_min = rng.uniform(*config.stray_sigma_px, count)
    s_maj = s_min * rng.uniform(*config.stray_elongation, count)
    ang = rng.uniform(0.0, math.pi, count)
    peak = rng.uniform(*config.stray_peak, count)
    h = int(min(math.ceil(3.5 * float(s_maj.max())), 15))
    k = np.arange(-h, h + 1, dtype=np.float64)
    x0 = np.round(u)
    y0 = np.round(v)
    X = x0[:, None, None] + k[None, None, :]
    Y = y0[:, None, None] + k[None, :, None]
    dx = X - u[:, None, None]
    dy = Y - v[:, None, None]
    c, s = np.cos(ang)[:, None, None], np.sin(ang)[:, None, None]
    a = (c * dx + s * dy) / s_maj[:, None, None]
    b = (-s * dx + c * dy) / s_min[:, None, None]
    val = peak[:, None, None] * np.exp(-0.5 * (a * a + b * b))
    return _sparse(width, height, np.broadcast_to(X, val.shape), np.broadcast_to(Y, val.shape), val)


def merge(a: Sparse, b: Sparse) -> Sparse:
    """``a + b`` on the union of their pixels (``(0 + a) + b``, as full-frame accumulation)."""
    if len(b[0]) == 0:
        return a
    if len(a[0]) == 0:
        return b
    flat = np.union1d(a[0], b[0])
    val = np.zeros(len(flat))
    val[np.searchsorted(flat, a[0])] += a[1]
    val[np.searchsorted(flat, b[0])] += b[1]
    return flat, val


def _sparse(width: int, height: int, X: Array, Y: Array, val: Array) -> Sparse:
    """Sum ``val`` at integer pixel coordinates ``(X, Y)`` inside the image."""
    inside = (X >= 0) & (X < width) & (Y >= 0) & (Y < height)
    flat = (Y[inside] * width + X[inside]).astype(np.intp)
    uniq, inv = np.unique(flat, return_inverse=True)
    return uniq, np.bincount(inv.ravel(), weights=val[inside], minlength=len(uniq))


__all__ = ["Sparse", "empty", "led_spots", "merge", "near_image", "round_spots", "stray_spots"]
