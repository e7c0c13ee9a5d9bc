"""The stent as the simulator scans it and seats it: CT fiducial localisation and reseating.

Two sources of the error model (:mod:`navigation.sim.error_model`) that sit between the
stent's true beads and the plan the navigation is given:

* **CT localisation** (``ct_localisation = "segmented"``): the beads at their TRUE centres are
  scanned (:func:`planning.phantom_scan.scan_beads`: the model's voxel, PSF, noise and
  streaks, seeded per world) and segmented by the product's own
  :func:`planning.fiducials.localise_beads`; the plan's fiducial coordinates are what the
  segmentation finds (named by :meth:`~planning.fiducials.BeadLocalisation.match` after the
  stent's design positions — the true centres: the stent is built as designed — within
  3 mm), each with the FLE the segmentation estimates (never the truth);
* **reseating** (``stent_reseat_mm`` / ``stent_reseat_deg``): at surgery the stent sits at
  ``T_ct_stent`` against its scan pose (a rotation about the bead centroid, per-axis σ
  ``deg/√3``, and a translation, per-axis σ ``mm/√3``), so the beads a digitizer seats on are
  ``T_ct_stent · b`` in the jaw's ct frame while the CT shows ``b``.

:func:`scan_stent` draws both for one world and returns a :class:`StentScan`.  Units: m, rad.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from navigation.sim.error_model import ErrorModel
from planning import se3
from planning.errors import InputError
from planning.fiducials import BeadLocalisation, BeadSpec, localise_beads
from planning.phantom import BEAD_R, HU
from planning.phantom_scan import ScanSpec, scan_beads
from planning.se3 import Array

MM = 1e-3


@dataclass(frozen=True)
class StentScan:
    """One world's stent: ``true_ct`` (name → TRUE bead centre at the scan, ct [m]),
    ``localised_ct`` (name → the segmented centre the plan is given), ``fle`` (name → the
    segmentation's FLE estimate, 3-D RMS [m]), ``T_ct_stent`` (the stent at surgery against
    its scan pose), ``localisation`` (the segmentation's result, ``None`` when exact) and the
    estimator's stated reseating repeatability ``reseat_spec`` = (3-D RMS [m], RMS [rad])."""

    true_ct: dict[str, Array]
    localised_ct: dict[str, Array]
    fle: dict[str, float]
    T_ct_stent: Array
    localisation: BeadLocalisation | None
    reseat_spec: tuple[float, float] = (0.0, 0.0)

    @property
    def at_surgery(self) -> dict[str, Array]:
        """name → the TRUE bead centre at surgery in the jaw's ct [m] (reseated)."""
        return {n: se3.apply(self.T_ct_stent, p) for n, p in self.true_ct.items()}

    @property
    def fle_rms(self) -> float:
        """RMS of the estimated per-bead CT FLE [m] (3-D)."""
        return math.sqrt(float(np.mean([f * f for f in self.fle.values()]))) if self.fle else 0.0

    def localisation_errors(self) -> dict[str, float]:
        """name → |localised − true| [m] (truth: for the error budget only)."""
        return {n: float(np.linalg.norm(self.localised_ct[n] - p)) for n, p in self.true_ct.items()}

    def reseat_covariance(self, target_ct: ArrayLike) -> Array:
        """Covariance (3×3, ct) [m²] that the stated reseating puts on a point at ``target_ct``
        (the estimator's: from ``reseat_spec``, the beads' centroid and the target)."""
        t, r = self.reseat_spec
        arm = se3.as_array(target_ct, (3,), "target_ct") - np.mean(
            list(self.localised_ct.values()), axis=0
        )
        X = np.array([[0, -arm[2], arm[1]], [arm[2], 0, -arm[0]], [-arm[1], arm[0], 0]])
        return (t * t / 3.0) * np.eye(3) + (r * r / 3.0) * (X @ X.T)

    def to_dict(self) -> dict[str, Any]:
        """Figures in file units (mm, degrees): the estimated FLE, the true localisation
        errors and the reseat's size (its translation at the beads' centroid)."""
        err = self.localisation_errors()
        c = np.mean(list(self.true_ct.values()), axis=0)
        return {
            "ct_fle_mm": {n: f / MM for n, f in self.fle.items()},
            "ct_localisation_error_mm": {n: e / MM for n, e in err.items()},
            "stent_reseat_mm": float(np.linalg.norm(se3.apply(self.T_ct_stent, c) - c) / MM),
            "stent_reseat_deg": math.degrees(se3.rotation_distance(self.T_ct_stent, np.eye(4))),
        }


def reseat_pose(
    rng: np.random.Generator, translation: float, rotation: float, centre: ArrayLike
) -> Array:
    """A reseating ``T_ct_stent``: a rotation about ``centre`` [m] of per-axis σ
    ``rotation/√3`` [rad] and a translation of per-axis σ ``translation/√3`` [m]."""
    if (
        not (math.isfinite(translation) and math.isfinite(rotation))
        or min(translation, rotation) < 0
    ):
        raise InputError(
            field="stent reseat", value=(translation, rotation), expected="finite values ≥ 0"
        )
    c = se3.as_array(centre, (3,), "centre")
    w = rng.normal(0.0, rotation / math.sqrt(3.0), 3)
    t = rng.normal(0.0, translation / math.sqrt(3.0), 3)
    R = se3.from_rotvec(w)[:3, :3]
    return se3.make_transform(R, c - R @ c + t)


def scan_stent(
    fiducials_ct: Mapping[str, ArrayLike], errors: ErrorModel, seed: int | list[int]
) -> StentScan:
    """Scan and seat the stent whose TRUE bead centres are ``fiducials_ct`` (module docstring),
    seeded by ``seed``.  Raises :class:`InputError` when the segmentation misses a bead."""
    true = {n: se3.as_array(p, (3,), f"fiducials_ct[{n!r}]") for n, p in fiducials_ct.items()}
    if len(true) < 3:
        raise InputError(field="fiducials_ct", value=len(true), expected="≥ 3 beads")
    rng = np.random.default_rng(seed)
    loc: BeadLocalisation | None = None
    if errors.ct_localisation == "segmented":
        spec = ScanSpec(
            voxel=errors.ct_voxel_mm * MM, psf=errors.ct_psf_mm * MM,
            noise_hu=errors.ct_noise_hu, streak_hu=errors.ct_streak_hu,
            bead_radius=BEAD_R * MM, bead_hu=HU["bead"], background_hu=HU["stent"],
        )  # fmt: skip
        volume = scan_beads(np.stack(list(true.values())), spec, rng)
        loc = localise_beads(volume, BeadSpec(diameter=2 * BEAD_R * MM), expected=len(true))
        named = loc.match(true)
        localised = {n: named[n].centre.copy() for n in true}
        fle = {n: float(named[n].fle) for n in true}
    else:
        localised = {n: p.copy() for n, p in true.items()}
        fle = {n: 0.0 for n in true}
    t, r = errors.stent_reseat_mm * MM, math.radians(errors.stent_reseat_deg)
    centre = np.mean(list(true.values()), axis=0)
    T = reseat_pose(rng, t, r, centre) if (t > 0 or r > 0) else np.eye(4)
    return StentScan(true, localised, fle, T, loc, (t, r))


__all__ = ["StentScan", "reseat_pose", "scan_stent"]
