"""Fiducial beads localised in a CT image: the plan's fiducial coordinates as the scan shows them.

A stent's radio-opaque beads are found in the volume (:class:`~planning.ct.CTVolume`, e.g.
:func:`planning.dicom.read_dicom_series`) at its own voxel size:

1. **threshold** at ``BeadSpec.threshold_hu`` (above bone and dentin, below the bead);
2. **3-D connected components** (26-connectivity, :func:`scipy.ndimage.label`);
3. a **size and shape gate** for a bead of the known ``diameter``: the thresholded
   component's equivalent diameter within ``size_range`` of it, the weighted second moments
   no more elongated than ``max_elongation``, the bead's neighbourhood inside the volume;
4. an **intensity-weighted sub-voxel centroid**: within a sphere of radius ``r + pad`` about
   the estimate (``pad = max(r/2, 2 voxels)``) every voxel weighs its HU above a local
   background — a plane fitted robustly to a shell outside that sphere, so a gradient of the
   surroundings does not pull the centre — iterated three times;
5. a **localisation uncertainty** per bead (``fle``, 3-D RMS): the image noise (the shell's
   robust σ about its plane) propagated through the weighted centroid, a partial-volume and
   sampling term ``h/√12 · h/d`` per axis (``h`` the largest voxel spacing, ``d`` the bead
   diameter) and the scanner's ``stated_fle`` in quadrature.

A bead whose weighted sphere leaves the volume is rejected; its shell may be cut by the
volume's edge (the background is fitted to what remains).

The result (:class:`BeadLocalisation`) carries each bead's centre with its quality figures
and what the gate rejected; :meth:`BeadLocalisation.match` names the beads after the plan's
expected positions.  Units: m and HU.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy import ndimage
from scipy.optimize import linear_sum_assignment

from planning.ct import CTVolume
from planning.errors import InputError
from planning.se3 import Array, as_array

MM = 1e-3
#: Centroid iterations (each re-centres the weighted sphere).
ITERATIONS = 3


@dataclass(frozen=True)
class BeadSpec:
    """The beads looked for.  diameter [m]; threshold_hu [HU]; size_range: accepted equivalent
    diameter of a thresholded component as fractions of ``diameter``; max_elongation: largest
    √(λmax/λmin) of its weighted second moments; stated_fle: the scanner's stated geometric
    accuracy (3-D RMS [m]) added to each bead's estimate (0: none stated)."""

    diameter: float = 2.0 * MM
    threshold_hu: float = 2000.0
    size_range: tuple[float, float] = (0.5, 1.5)
    max_elongation: float = 1.5
    stated_fle: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.diameter) and 0.3 * MM <= self.diameter <= 10 * MM):
            raise InputError(
                field="diameter", value=f"{self.diameter:g} m", expected="0.3–10 mm in metres"
            )
        if not (math.isfinite(self.threshold_hu) and -500.0 <= self.threshold_hu <= 30000.0):
            raise InputError(
                field="threshold_hu", value=self.threshold_hu, expected="-500–30000 HU"
            )
        lo, hi = self.size_range
        if not (0.0 < lo < 1.0 < hi <= 5.0):
            raise InputError(
                field="size_range", value=self.size_range, expected="(lo, hi), 0 < lo < 1 < hi ≤ 5"
            )
        if not (math.isfinite(self.max_elongation) and self.max_elongation >= 1.0):
            raise InputError(field="max_elongation", value=self.max_elongation, expected="≥ 1")
        if not (math.isfinite(self.stated_fle) and 0.0 <= self.stated_fle <= 5 * MM):
            raise InputError(
                field="stated_fle", value=f"{self.stated_fle:g} m", expected="0–5 mm in metres"
            )


@dataclass(frozen=True)
class LocalisedBead:
    """One bead found in the volume.

    centre: ct position [m]; fle: its estimated localisation error, 3-D RMS [m];
    diameter: the thresholded component's equivalent diameter [m]; elongation: √(λmax/λmin)
    of its weighted second moments; contrast: peak HU above the local background; noise_hu:
    the background's robust σ [HU]; n_voxels: voxels above the threshold.
    """

    centre: Array
    fle: float
    diameter: float
    elongation: float
    contrast: float
    noise_hu: float
    n_voxels: int

    def to_dict(self) -> dict[str, Any]:
        """File units: mm, HU."""
        return {
            "centre_mm": [float(v / MM) for v in self.centre],
            "fle_mm": self.fle / MM,
            "diameter_mm": self.diameter / MM,
            "elongation": self.elongation,
            "contrast_hu": self.contrast,
            "noise_hu": self.noise_hu,
            "n_voxels": self.n_voxels,
        }


@dataclass(frozen=True)
class BeadLocalisation:
    """The beads of one volume: ``beads`` (sorted along ct z, y, x), ``rejected`` (why each
    other component above the threshold failed the gate), the ``spacing`` (3,) [m] and the
    ``spec`` used."""

    beads: tuple[LocalisedBead, ...]
    rejected: tuple[str, ...]
    spacing: Array
    spec: BeadSpec

    @property
    def points(self) -> Array:
        """(n, 3) bead centres [m, ct]."""
        return np.array([b.centre for b in self.beads]).reshape(-1, 3)

    @property
    def fle_rms(self) -> float:
        """RMS over the beads of their estimated FLE [m] (3-D)."""
        return math.sqrt(float(np.mean([b.fle**2 for b in self.beads]))) if self.beads else 0.0

    def match(
        self, expected: Mapping[str, ArrayLike], max_distance: float = 3.0 * MM
    ) -> dict[str, LocalisedBead]:
        """Name the beads after ``expected`` (name → the design position [m, ct]): the
        assignment of least total distance; every name needs a bead within ``max_distance``
        [m].  Raises :class:`InputError` naming a bead that is missing."""
        names = list(expected)
        if not names:
            raise InputError(field="expected", value="{}", expected="at least one named position")
        E = np.stack([as_array(expected[n], (3,), f"expected[{n!r}]") for n in names])
        if not self.beads:
            raise InputError(
                field=f"CT bead {names[0]}", value="no bead found in the volume",
                expected=f"{len(names)} beads (rejected: {'; '.join(self.rejected) or 'none'})",
            )  # fmt: skip
        D = np.linalg.norm(E[:, None, :] - self.points[None, :, :], axis=2)
        rows, cols = linear_sum_assignment(D)
        found = dict(zip(rows.tolist(), cols.tolist()))
        out: dict[str, LocalisedBead] = {}
        for i, name in enumerate(names):
            j = found.get(i)
            if j is None or D[i, j] > max_distance:
                near = float(D[i].min()) / MM
                raise InputError(
                    field=f"CT bead {name}",
                    value=f"nearest bead {near:.2f} mm from the expected position",
                    expected=f"a bead within {max_distance / MM:g} mm",
                )
            out[name] = self.beads[j]
        return out

    def to_dict(self) -> dict[str, Any]:
        """File units: mm."""
        return {
            "beads": [b.to_dict() for b in self.beads],
            "rejected": list(self.rejected),
            "voxel_mm": [float(v / MM) for v in self.spacing],
            "fle_rms_mm": self.fle_rms / MM,
            "diameter_mm": self.spec.diameter / MM,
            "threshold_hu": self.spec.threshold_hu,
        }


def _plane_fit(P: Array, v: Array) -> tuple[Array, float]:
    """Robust plane ``v ≈ a + g·p`` (one 3-MAD trim) → (a, g) and the residuals' robust σ."""
    M = np.column_stack([np.ones(len(P)), P])
    coef = np.linalg.lstsq(M, v, rcond=None)[0]
    r = v - M @ coef
    mad = 1.4826 * float(np.median(np.abs(r - np.median(r))))
    keep = np.abs(r) <= 3.0 * mad + 1e-9
    if keep.sum() >= 8:
        coef = np.linalg.lstsq(M[keep], v[keep], rcond=None)[0]
        r = v[keep] - M[keep] @ coef
        mad = 1.4826 * float(np.median(np.abs(r - np.median(r))))
    return coef, mad


def _bead(
    vol: CTVolume, labels: np.ndarray, lab: int, sl: tuple[slice, ...], spec: BeadSpec
) -> LocalisedBead | str:
    """Localise component ``lab`` (bounding slices ``sl``), or the reason it is rejected."""
    hu = vol.hu
    A = vol.A_ct_voxel
    L = A[:3, :3]
    h = vol.spacing
    r = spec.diameter / 2.0
    mask = labels[sl] == lab
    n_t = int(mask.sum())
    kji = np.argwhere(mask) + np.array([s.start for s in sl])
    ijk0 = kji[:, ::-1].mean(axis=0)
    where = "component at voxel (" + ", ".join(f"{v:.0f}" for v in ijk0) + ")"
    d_eq = (6.0 * n_t * float(np.prod(h)) / math.pi) ** (1.0 / 3.0)
    lo, hi = spec.size_range
    if not (lo * spec.diameter <= d_eq <= hi * spec.diameter):
        return (
            f"{where}: equivalent diameter {d_eq / MM:.2f} mm, expected "
            f"{lo * spec.diameter / MM:.2f}–{hi * spec.diameter / MM:.2f} mm"
        )
    pad = max(0.5 * r, 2.0 * float(h.max()))
    r_in, r_out = r + pad, r + 2.0 * pad
    half = np.ceil(r_out / h).astype(int) + 1  # (i, j, k) half-size of the box
    need = np.ceil(r_in / h).astype(int)  # the weighted sphere must lie inside the volume
    ijk = ijk0.copy()
    dims = np.array(vol.dims)
    for _ in range(ITERATIONS):
        c = np.round(ijk).astype(int)
        if np.any(c - need < 0) or np.any(c + need >= dims):
            return f"{where}: the bead's neighbourhood leaves the volume"
        lo_i, hi_i = np.maximum(c - half, 0), np.minimum(c + half + 1, dims)
        box = (slice(lo_i[2], hi_i[2]), slice(lo_i[1], hi_i[1]), slice(lo_i[0], hi_i[0]))
        sub = hu[box].astype(np.float64)
        other = (labels[box] > 0) & (labels[box] != lab)
        kk, jj, ii = np.meshgrid(*(np.arange(a.start, a.stop) for a in box), indexing="ij")
        idx = np.stack([ii, jj, kk], axis=-1).reshape(-1, 3).astype(np.float64)
        P = (idx - ijk) @ L.T  # offsets from the estimate [m]
        d = np.linalg.norm(P, axis=1)
        v = sub.reshape(-1)
        free = ~other.reshape(-1)
        shell = (d > r_in) & (d <= r_out) & free & (v < spec.threshold_hu)
        inner = (d <= r_in) & free
        if shell.sum() < 16:
            return f"{where}: too few background voxels around it ({int(shell.sum())})"
        coef, noise = _plane_fit(P[shell], v[shell])
        bg = coef[0] + P @ coef[1:]
        w = np.clip(v - bg, 0.0, None) * inner
        total = float(w.sum())
        if total <= 0.0:
            return f"{where}: no contrast above the background"
        shift = (w @ P) / total
        ijk = ijk + np.linalg.solve(L, shift)
    centre = A[:3, :3] @ ijk + A[:3, 3]
    Pc = P - shift
    C = (Pc * w[:, None]).T @ Pc / total
    lam = np.linalg.eigvalsh(C)
    elong = math.sqrt(lam[-1] / max(lam[0], 1e-30))
    if elong > spec.max_elongation:
        return f"{where}: elongation {elong:.2f}, expected ≤ {spec.max_elongation:g}"
    var_noise = noise**2 * np.sum((Pc**2) * inner[:, None], axis=0) / total**2
    hmax = float(h.max())
    var_pv = (hmax / math.sqrt(12.0) * hmax / spec.diameter) ** 2
    fle = math.sqrt(float(np.sum(var_noise)) + 3.0 * var_pv + spec.stated_fle**2)
    contrast = float(np.max(v[inner] - bg[inner]))
    return LocalisedBead(centre, fle, d_eq, elong, contrast, noise, n_t)


def localise_beads(
    volume: CTVolume, spec: BeadSpec | None = None, expected: int | None = None
) -> BeadLocalisation:
    """Find the beads of ``spec`` in ``volume`` (module docstring).  With ``expected`` the
    count must match: :class:`InputError` names how many were found and why others failed."""
    if not isinstance(volume, CTVolume):
        raise InputError(field="volume", value=type(volume).__name__, expected="a CTVolume")
    spec = spec or BeadSpec()
    if expected is not None and (
        isinstance(expected, bool) or not isinstance(expected, int) or expected < 1
    ):
        raise InputError(field="expected", value=expected, expected="an integer ≥ 1 or None")
    h = volume.spacing
    if float(h.max()) > spec.diameter / 2.0:
        raise InputError(
            field="voxel spacing",
            value=f"{float(h.max()) / MM:.3g} mm",
            expected=f"≤ half the bead diameter ({spec.diameter / 2 / MM:.3g} mm)",
        )
    labels, _ = ndimage.label(volume.hu >= spec.threshold_hu, structure=np.ones((3, 3, 3)))
    beads: list[LocalisedBead] = []
    rejected: list[str] = []
    for lab, sl in enumerate(ndimage.find_objects(labels), start=1):
        if sl is None:
            continue
        got = _bead(volume, labels, lab, sl, spec)
        (rejected if isinstance(got, str) else beads).append(got)  # type: ignore[arg-type]
    beads.sort(key=lambda b: (b.centre[2], b.centre[1], b.centre[0]))
    out = BeadLocalisation(tuple(beads), tuple(rejected), h.copy(), spec)
    if expected is not None and len(beads) != expected:
        raise InputError(
            field="CT beads", value=f"{len(beads)} found",
            expected=f"{expected} (rejected: {'; '.join(rejected) or 'none'})",
        )  # fmt: skip
    return out


def localise_beads_in_series(
    source: str | os.PathLike[str], spec: BeadSpec | None = None, expected: int | None = None
) -> BeadLocalisation:
    """:func:`localise_beads` on the DICOM series at ``source`` (a directory or a file)."""
    from planning.dicom import read_dicom_series

    return localise_beads(read_dicom_series(source), spec, expected)


__all__ = [
    "BeadLocalisation",
    "BeadSpec",
    "LocalisedBead",
    "localise_beads",
    "localise_beads_in_series",
]
