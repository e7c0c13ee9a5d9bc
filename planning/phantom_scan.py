"""A simulated cone-beam CT of a stent's fiducial beads, at the scanner's voxel size.

The phantom's own volume (:mod:`planning.phantom`) is built at a coarse pitch for slicing
and planning; the beads the plan's fiducials come from are scanned here as a dental CBCT
would show them (:class:`ScanSpec`):

* **partial volume** — each voxel holds the fraction of it inside a bead (``supersample``³
  sub-samples per voxel on the bead's surface), mixed between the bead's and the acrylic's HU;
* the scanner's **point-spread function** — a Gaussian of σ ``psf`` [m];
* **streaks** — beam-hardening and scatter streaks next to dense beads: ``streaks`` straight
  lines per bead in the axial plane (the gantry's plane), each passing within a bead radius
  of the centre (uniform offset), of amplitude ± ``streak_hu`` (random sign), a Gaussian
  cross-section of σ one voxel (≥ 0.2 mm) and decaying as ``exp(−|s| / 10 mm)`` along it,
  drawn within 6 mm of its bead;
* **noise** — white, σ ``noise_hu``; HU rounded to integers (as a DICOM int16 series stores).

The anatomy is left out: the beads sit in the stent's acrylic (``background_hu``), at least
3 mm from bone, which is outside every bead's localisation shell.  Everything is seeded.
Units: m, HU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.ndimage import gaussian_filter

from planning.ct import CTVolume
from planning.errors import InputError
from planning.se3 import Array, as_array

MM = 1e-3
#: Margin of the scanned box around the bead centres [m].
MARGIN = 4.0 * MM
#: Along-line decay length of a streak [m].
STREAK_DECAY = 10.0 * MM
#: How far from its bead a streak is drawn [m] (half the closest bead spacing of a stent).
STREAK_REACH = 6.0 * MM


@dataclass(frozen=True)
class ScanSpec:
    """voxel [m]; psf: σ of the point-spread function [m]; noise_hu: σ [HU]; streak_hu:
    streak amplitude [HU]; streaks: per bead; bead_radius [m]; bead_hu / background_hu [HU];
    supersample: sub-samples per voxel edge on a bead's surface."""

    voxel: float = 0.3 * MM
    psf: float = 0.25 * MM
    noise_hu: float = 60.0
    streak_hu: float = 300.0
    streaks: int = 2
    bead_radius: float = 1.0 * MM
    bead_hu: float = 3000.0
    background_hu: float = 120.0
    supersample: int = 5

    def __post_init__(self) -> None:
        checks = {
            "voxel": (self.voxel, 0.05 * MM, 1.0 * MM),
            "psf": (self.psf, 0.0, 2.0 * MM),
            "noise_hu": (self.noise_hu, 0.0, 1000.0),
            "streak_hu": (self.streak_hu, 0.0, 5000.0),
            "bead_radius": (self.bead_radius, 0.2 * MM, 5.0 * MM),
        }
        for name, (v, lo, hi) in checks.items():
            if isinstance(v, bool) or not (math.isfinite(v) and lo <= v <= hi):
                raise InputError(field=name, value=v, expected=f"{lo:g}–{hi:g} (m, HU)")
        for name, v, lo, hi in (("streaks", self.streaks, 0, 10), ("supersample", self.supersample, 1, 11)):  # fmt: skip
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise InputError(field=name, value=v, expected=f"an integer {lo}–{hi}")
        if not self.bead_hu > self.background_hu:
            raise InputError(
                field="bead_hu",
                value=self.bead_hu,
                expected=f"> background_hu {self.background_hu:g}",
            )


def _occupancy(X: Array, centre: Array, r: float, h: float, s: int) -> Array:
    """Fraction of each voxel (centres ``X`` (..., 3), edge ``h``) inside the sphere."""
    d = np.linalg.norm(X - centre, axis=-1)
    occ = (d <= r - h * math.sqrt(3) / 2).astype(np.float64)
    band = np.abs(d - r) < h * math.sqrt(3) / 2
    if s > 1 and band.any():
        off = (np.arange(s) + 0.5) / s - 0.5
        sub = np.stack(np.meshgrid(off, off, off, indexing="ij"), axis=-1).reshape(-1, 3) * h
        pts = X[band][:, None, :] + sub[None]
        occ[band] = np.mean(np.linalg.norm(pts - centre, axis=-1) <= r, axis=1)
    elif band.any():
        occ[band] = (d[band] <= r).astype(np.float64)
    return occ


def scan_beads(
    centres: ArrayLike, spec: ScanSpec | None = None, seed: int | np.random.Generator = 0
) -> CTVolume:
    """A CBCT of beads at ``centres`` (n, 3) [m, ct] (module docstring): a volume covering
    them with :data:`MARGIN`, voxel (0, 0, 0) on the ``spec.voxel`` grid of the ct origin."""
    spec = spec or ScanSpec()
    C = as_array(centres, (None, 3), "centres")
    if len(C) < 1:
        raise InputError(field="centres", value=0, expected="at least one bead")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    h = spec.voxel
    lo = np.floor((C.min(axis=0) - MARGIN) / h) * h
    n = (np.ceil((C.max(axis=0) + MARGIN - lo) / h)).astype(int) + 1
    if int(np.prod(n)) > 20_000_000:
        raise InputError(
            field="centres", value=f"a {n[0]}×{n[1]}×{n[2]} voxel box",
            expected="beads within a box of ≤ 20 M voxels",
        )  # fmt: skip
    frac = np.zeros((n[2], n[1], n[0]))  # [k, j, i]
    r = spec.bead_radius
    reach = math.ceil(r / h) + 2
    for c in C:
        c0 = np.round((c - lo) / h).astype(int)
        a, b = np.maximum(c0 - reach, 0), np.minimum(c0 + reach + 1, n)
        kk, jj, ii = np.meshgrid(*(np.arange(a[q], b[q]) for q in (2, 1, 0)), indexing="ij")
        X = lo + np.stack([ii, jj, kk], axis=-1) * h
        box = (slice(a[2], b[2]), slice(a[1], b[1]), slice(a[0], b[0]))
        frac[box] = np.maximum(frac[box], _occupancy(X, c, r, h, spec.supersample))
    hu = spec.background_hu + (spec.bead_hu - spec.background_hu) * frac
    if spec.psf > 0:
        hu = gaussian_filter(hu, spec.psf / h, mode="nearest")
    if spec.streak_hu > 0 and spec.streaks > 0:
        hu += _streaks(C, lo, n, spec, rng)
    if spec.noise_hu > 0:
        hu += rng.normal(0.0, spec.noise_hu, hu.shape)
    return CTVolume.from_array(np.round(hu).astype(np.float32), (h, h, h), lo)


def _streaks(C: Array, lo: Array, n: Array, spec: ScanSpec, rng: np.random.Generator) -> Array:
    """The streak field (module docstring) on the volume's grid [HU], drawn within
    :data:`STREAK_REACH` of each bead (beyond, no other bead's localisation sees it)."""
    h = spec.voxel
    width = max(h, 0.2 * MM)
    out = np.zeros((n[2], n[1], n[0]))
    reach = math.ceil(STREAK_REACH / h)
    for c in C:
        c0 = np.round((c - lo) / h).astype(int)
        a, b = np.maximum(c0 - reach, 0), np.minimum(c0 + reach + 1, n)
        kk, jj, ii = np.meshgrid(*(np.arange(a[q], b[q]) for q in (2, 1, 0)), indexing="ij")
        X, Y, Z = (lo[0] + ii * h, lo[1] + jj * h, lo[2] + kk * h)
        box = (slice(a[2], b[2]), slice(a[1], b[1]), slice(a[0], b[0]))
        for _ in range(spec.streaks):
            th = rng.uniform(0.0, math.pi)
            u = np.array([math.cos(th), math.sin(th), 0.0])
            perp = np.cross(u, rng.normal(size=3))
            perp /= np.linalg.norm(perp)
            p0 = c + perp * spec.bead_radius * rng.uniform()
            amp = spec.streak_hu * (1.0 if rng.uniform() < 0.5 else -1.0)
            dx, dy, dz = X - p0[0], Y - p0[1], Z - p0[2]
            s = dx * u[0] + dy * u[1]
            rho2 = (dx - s * u[0]) ** 2 + (dy - s * u[1]) ** 2 + dz**2
            out[box] += amp * np.exp(-rho2 / (2 * width**2) - np.abs(s) / STREAK_DECAY)
    return out


__all__ = ["ScanSpec", "scan_beads"]
