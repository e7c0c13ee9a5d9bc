"""Geometric ("physical method") marker identification among unlabelled 3D points.

Paper III.B.2: the triangulated LED positions are matched to the known marker
geometries and each marker's pose follows by SVD (Arun/Umeyama, with the reflection
guard).  The search works on the distance matrix, never on all point combinations:

1. **Noise model.**  Each triangulated point has an anisotropic error: lateral
   ``σ_lat = Z·σ_px/f`` and along the viewing ray ``σ_ray = Z²·√2·σ_px/(f·B)``
   (:class:`NoiseModel`).  A segment's length tolerance follows from the two points'
   ellipsoids projected on the segment (``distance_tol_m`` floor, ``n_sigma`` σ).
2. **Seeds.**  Point pairs whose length matches some model segment form a graph; its
   triangles are looked up (sorted-side table, ``searchsorted``) among the model's
   ordered non-collinear LED triangles → correspondence seeds (marker, 3 LEDs ↔ 3 points).
3. **Extension.**  Each seed is grown to all LEDs of its marker by distances alone:
   the point whose distances to the three seed points match the LED's model distances.
4. **Fit and verify.**  Unique correspondences are fitted in one batched SVD; every LED
   is re-associated to the nearest point under the noise model and refitted; a
   hypothesis passes with ≥ ``min_leds`` non-collinear LEDs, normalised residuals within
   the gates, and — for markers with a normal — the LEDs facing the camera
   (``n_cam · (−p̂) > min_facing_cos``), which removes the 180° flip of planar patterns.
5. **Global choice.**  Hypotheses compete for points and markers; the selection that
   explains the most LEDs wins (score = LEDs − ``rms_weight``·nrms/``max_nrms``).  A marker
   whose interpretation differs between near-optimal selections (within ``tie_margin``)
   is reported **ambiguous**, never guessed.

The LED-count rule (see the analysis in :mod:`navigation.markers.design`): a pose needs
``min_leds`` = 4 LEDs by default: ``ok`` with all of them, ``partial`` with 1–2 hidden.
Three LEDs fix a pose only through one triangle, and on the 20 mm grid most LED
triangles recur in several markers; worse, any three points reproducing a model
triangle within noise look like a marker — with ``min_leds=3`` random stray points gave
44 false poses per 1000 frames of 20 strays, and three points of a 20 mm grid often
fit.  ``min_leds=3`` is available (3-LED fits under the stricter ``max_chi_3`` gate, and
only when no other marker or pose explains the same points).  With ≥ 4 LEDs: 0 false
poses in 1000 such frames, and no pose from stray points alone in the tests.  A fit
failing the residual gates is retried once without its worst LED (a centroid biased by
a stray reflection merged with the spot).

**Exclusivity** is part of step 5: one hypothesis per marker, one marker per point, so a
view two designs share resolves once the other marker is found elsewhere in the frame.
With the default T/L/Seven and one random LED hidden per marker this gives at best
≈ 77 % identified frame by frame (the bound the design checker's confusion classes
allow; measured the same, see the tests) — the rest needs **continuity**: a
:class:`PosePrior` per marker (its last pose and age, kept by
:class:`navigation.tracking.tracker.Tracker`).  Among hypotheses that passed the gates, those
within the motion bound of their marker's prior score ``prior_bonus`` more, and may use
``prior_min_leds`` (3) LEDs; the pose is always fitted and gated on this frame's points.
**Suspect** points (a spot merged with a stray reflection) identify but never pose.

The common frame takes a shortcut before the search (:meth:`Identifier._clusters`):
points linked by distances no longer than a marker's longest LED-to-LED link form
clusters; an isolated cluster congruent with exactly one marker is labelled by LED
distance signatures, fitted and gated in one batch (several link levels for marker sets
whose links differ).  Everything left goes through the seed-and-extend search above.
The shortcut claims only what no other interpretation contests, and agrees with the
search (tested).

Modules: :mod:`navigation.markers.identify.config` (noise model, tolerances, result),
:mod:`navigation.markers.identify.seeds` (steps 2–3: triangle tables, lookup, extension),
:mod:`navigation.markers.identify.verify` (step 4), :mod:`navigation.markers.identify.select` (step 5),
:mod:`navigation.markers.identify.prior` (continuity), :mod:`navigation.markers.identify.clusters` (the
shortcut); this module holds :class:`Identifier`, which runs them frame by frame, and
re-exports the public names.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.distance import cdist

from navigation.markers.batch_fit import BatchFit, batch_rigid_fit, is_collinear, is_fragile
from navigation.markers.geometry import MarkerGeometry
from navigation.markers.identify.clusters import ClusterShortcut
from navigation.markers.identify.config import Identification, IdentifyConfig, NoiseModel
from navigation.markers.identify.prior import PosePrior, PriorArrays, check_priors, prior_arrays
from navigation.markers.identify.seeds import (
    FAR_M,
    DetectedTriangles,
    detected_triangles,
    extend_seeds,
    lookup_seeds,
    neighbours,
    segment_tolerances,
    triangle_tables,
)
from navigation.markers.identify.select import Chosen, claim_uncontested, select_exclusive
from navigation.markers.identify.verify import HypothesisVerifier
from navigation.markers.pose import MarkerPose, MarkerStatus
from planning.errors import InputError
from planning.se3 import Array, as_array


class Identifier(ClusterShortcut, HypothesisVerifier):
    """Identification compiled for one marker set and one configuration.

    Construction builds the distance and triangle tables once; :meth:`run` then costs a
    few dozen vectorised numpy calls per frame.

    Frame by frame: the cluster shortcut (:meth:`_clusters`) claims the markers that stand
    alone; the search (:meth:`_general`) takes the rest, in two stages.  Stage A seeds
    only from each marker's *primary* triangles (a small set such that every view of at
    least ``max(min(4, n), n − 2)`` of its n LEDs contains one,
    :func:`navigation.markers.identify.seeds.primary_triangles`) and verifies only hypotheses that
    matched every LED; a passing full fit that no other interpretation contests is claimed
    (:func:`navigation.markers.identify.select.claim_uncontested`).  Stage B runs only if some
    marker is still unclaimed: all triangles among the unclaimed points, partial
    hypotheses, re-association and the global selection
    (:func:`navigation.markers.identify.select.select_exclusive`).
    """

    def __init__(
        self, markers: Sequence[MarkerGeometry], config: IdentifyConfig | None = None
    ) -> None:
        markers = list(markers)
        if not markers:
            raise InputError(field="markers", value="[]", expected="at least one marker")
        names = [m.name for m in markers]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise InputError(field="markers", value=sorted(dup), expected="unique marker names")
        self.markers = markers
        self.config = config or IdentifyConfig()
        J = len(markers)
        self.n_leds = np.array([m.n_leds for m in markers])
        n_max = int(self.n_leds.max())
        self.n_max = n_max
        self.leds = np.zeros((J, n_max, 3))
        self.valid = np.zeros((J, n_max), dtype=bool)
        self.dist = np.full((J, n_max, n_max), FAR_M)
        self.normals = np.zeros((J, 3))
        self.has_normal = np.zeros(J, dtype=bool)
        for j, m in enumerate(markers):
            n = m.n_leds
            self.leds[j, :n] = m.leds
            self.valid[j, :n] = True
            self.dist[j, :n, :n] = m.distances
            if m.normal is not None:
                self.normals[j] = m.normal
                self.has_normal[j] = True
        self.table_all, self.table_primary = triangle_tables(markers)
        segs = np.concatenate([m.segments() for m in markers])
        self.segments = np.unique(np.round(segs, 7))
        self.radius = float(max(m.extent for m in markers)) + 0.01
        self._signatures()
        self._cluster_tables()
        self._bits = (1 << np.arange(n_max)).astype(np.intp)
        self.fragile = np.zeros((J, 1 << n_max), dtype=bool)
        for j, m in enumerate(markers):
            for mask in range(1 << m.n_leds):
                used = [i for i in range(m.n_leds) if mask >> i & 1]
                self.fragile[j, mask] = len(used) >= 3 and is_fragile(m.leds[used])

    def _missing(self, timestamp: float) -> Identification:
        return Identification(
            [MarkerPose.missing(m.name, timestamp) for m in self.markers],
            [() for _ in self.markers],
            0,
        )

    # --- main entry ---------------------------------------------------------------------

    def run(
        self,
        points_cam: ArrayLike,
        timestamp: float = 0.0,
        *,
        suspect: ArrayLike | None = None,
        prior: Mapping[str, PosePrior] | None = None,
    ) -> Identification:
        """Identify every marker among ``points_cam`` (K, 3) [m] in ``cam``.

        ``suspect`` (K,) bools: points whose measurement may be biased (e.g. a spot merged
        with a stray reflection, see :class:`navigation.tracking.tracker.TrackerConfig`).  They
        count for recognising a marker but never for its pose: a chosen marker using one is
        refitted without it (``partial``) or, when the rest cannot fix a pose (fewer than
        ``min_leds``, collinear, or failing the gates), reported ``ambiguous`` without a
        pose.

        ``prior`` marker name → :class:`PosePrior` (continuity): among hypotheses that all
        passed the gates, those within the motion bound of their marker's prior (see
        :class:`IdentifyConfig`) get ``prior_bonus`` in the global choice, which resolves
        views that the geometry alone leaves ambiguous.
        """
        if (
            isinstance(points_cam, np.ndarray)
            and points_cam.dtype == np.float64
            and points_cam.ndim == 2
            and points_cam.shape[1] == 3
            and np.isfinite(points_cam).all()
        ):
            P = points_cam
        else:
            P = as_array(points_cam, (None, 3), "points_cam")
        K = len(P)
        if K < 3:
            return self._missing(timestamp)
        bad = self._suspect_mask(suspect, K)
        priors = check_priors(self.markers, prior)
        nm = self.config.noise
        v = P - nm.rig_center
        z2 = np.einsum("ij,ij->i", v, v)
        # variances along / across the viewing ray (NoiseModel.sigmas, without the rays)
        k = nm.centroid_noise_px / nm.focal_px
        tol2 = nm.led_tolerance_m**2
        var_lat = z2 * k**2 + tol2
        var_ray = (z2 * z2) * (2.0 * (k / nm.baseline_m) ** 2) + tol2
        # The unweighted fit mixes the points' anisotropic errors, so fit residuals are
        # normalised by each point's total variance (trace of its error ellipsoid).
        s2 = var_ray + 2.0 * var_lat
        D = cdist(P, P)
        chosen: Chosen = {}
        claimed = np.zeros(K + 1, dtype=bool)
        if self.cl_sizes:
            self._clusters(P, D, var_ray, s2, chosen, claimed)
        free = (~claimed[:K]).nonzero()[0]
        n_hyp = len(chosen)
        pri = None
        if priors and (len(chosen) < len(self.markers) or bad is not None):
            pri = prior_arrays(priors, len(self.markers), self.config)
        if len(chosen) < len(self.markers) and len(free) >= self._min_points(pri):
            rays = v / np.sqrt(z2)[:, None]
            open_markers = np.ones(len(self.markers), dtype=bool)
            open_markers[list(chosen)] = False
            if len(free) == K:
                n_hyp += self._general(P, D, rays, var_ray, var_lat, s2, open_markers, chosen, pri)
            else:
                sub: Chosen = {}
                n_hyp += self._general(
                    P[free],
                    D[np.ix_(free, free)],
                    rays[free],
                    var_ray[free],
                    var_lat[free],
                    s2[free],
                    open_markers,
                    sub,
                    pri,
                )
                for j, c in sub.items():
                    if c is None:
                        chosen[j] = None
                    else:
                        v, h = c
                        glob = np.where(v.corr >= 0, free[np.maximum(v.corr, 0)], -1)
                        chosen[j] = (v._replace(corr=glob), h)
        if bad is not None:
            self._unpose_suspect(P, s2, chosen, bad, pri)
        return self._results(chosen, timestamp, n_hyp)

    def _suspect_mask(self, suspect: ArrayLike | None, K: int) -> Array | None:
        """``suspect`` as (K+1,) bools (sentinel row K never suspect), or None if none is."""
        if suspect is None:
            return None
        arr = np.asarray(suspect)
        if arr.shape != (K,) or arr.dtype != np.bool_:
            raise InputError(
                field="suspect",
                value=f"shape {arr.shape}, dtype {arr.dtype}",
                expected=f"({K},) bools",
            )
        if not arr.any():
            return None
        return np.append(arr, False)

    def _unpose_suspect(
        self,
        P: Array,
        s2: Array,
        chosen: Chosen,
        bad: Array,
        pri: PriorArrays | None,
    ) -> None:
        """Refit chosen markers without their suspect points (see :meth:`run`)."""
        rows = [(j, c) for j, c in chosen.items() if c is not None and bad[c[0].corr[c[1]]].any()]
        if not rows:
            return
        hj = np.array([j for j, _ in rows], dtype=np.intp)
        corr = np.array([c[0].corr[c[1]] for _, c in rows])
        corr[bad[corr]] = -1
        fit, chi2, w = self._fit(P, s2, hj, corr)
        v = self._gate(P, hj, corr, fit.R, fit.t, fit.rms, fit.sv, chi2, w, pri, fit.centroid)
        for i, (j, _) in enumerate(rows):
            chosen[j] = (v, i) if v.ok[i] else None

    def _general(
        self,
        P: Array,
        D: Array,
        rays: Array,
        var_ray: Array,
        var_lat: Array,
        s2: Array,
        open_markers: Array,
        chosen: Chosen,
        pri: PriorArrays | None = None,
    ) -> int:
        """Seed-and-extend search (stages A and B) for the markers in ``open_markers``.

        Fills ``chosen`` (point indices local to ``P``); returns the number of hypotheses.
        ``pri``: the markers' priors (the consistent hypotheses get ``prior_bonus``).
        """
        cfg = self.config
        K = len(P)
        tol = segment_tolerances(P, D, rays, var_ray, var_lat, cfg.distance_tol_m, cfg.n_sigma)
        near = D <= self.radius
        tri = detected_triangles(D, tol, near, self.segments)
        if tri is None:
            return 0
        NB = neighbours(near, K)
        Dx = np.full((K + 1, K + 1), FAR_M)
        Dx[:K, :K] = D
        Tx = np.ones((K + 1, K + 1))
        Tx[:K, :K] = tol
        claimed = np.zeros(K + 1, dtype=bool)
        n_hyp = 0
        # stage A: full fits from primary triangles
        seeds = lookup_seeds(tri, self.table_primary, open_markers)
        if seeds is not None:
            hj, corr, anchor = extend_seeds(Dx, Tx, NB, *seeds, K, self.dist, self.valid)
            n_hyp += len(hj)
            count0 = (corr >= 0).sum(axis=1)
            full = count0 == self.n_leds[hj]
            if full.any():
                v = self._verify(P, s2, NB, hj[full], corr[full], anchor[full], False)
                claim_uncontested(v, hj, corr, count0, K, chosen, claimed)
        open_markers = open_markers.copy()
        open_markers[list(chosen)] = False
        if not open_markers.any() or int((~claimed[:K]).sum()) < self._min_points(pri):
            return n_hyp
        # stage B: everything else, on the unclaimed points and markers
        if claimed.any():
            keep = ~np.any(claimed[tri.abc], axis=1)
            tri = DetectedTriangles(tri.abc[keep], tri.s[keep], tri.tol[keep])
            Dx[claimed, :] = FAR_M
            Dx[:, claimed] = FAR_M
            NB = np.where(claimed[NB], K, NB)
        seeds = lookup_seeds(tri, self.table_all, open_markers)
        if seeds is None:
            return n_hyp
        hj, corr, anchor = extend_seeds(Dx, Tx, NB, *seeds, K, self.dist, self.valid)
        n_hyp += len(hj)
        keep = (corr >= 0).sum(axis=1) >= self._need(pri, hj)
        if not keep.any():
            return n_hyp
        v = self._verify(P, s2, NB, hj[keep], corr[keep], anchor[keep], cfg.reassociate, pri)
        select_exclusive(v, claimed, cfg.tie_margin, cfg.max_search_nodes, chosen)
        return n_hyp

    def _results(self, chosen: Chosen, timestamp: float, n_hyp: int) -> Identification:
        poses: list[MarkerPose] = []
        point_index: list[tuple[int, ...]] = []
        for j, m in enumerate(self.markers):
            c = chosen.get(j, _NOT_FOUND)
            if c is _NOT_FOUND:
                poses.append(MarkerPose.missing(m.name, timestamp))
                point_index.append(())
            elif c is None:
                poses.append(
                    MarkerPose(m.name, MarkerStatus.AMBIGUOUS, None, float("nan"), (), timestamp)
                )
                point_index.append(())
            else:
                v, h = c
                row = v.corr[h].tolist()
                leds = tuple(i for i, p in enumerate(row) if p >= 0)
                T = _EYE4.copy()
                T[:3, :3] = v.R[h]
                T[:3, 3] = v.t[h]
                status = MarkerStatus.OK if len(leds) == m.n_leds else MarkerStatus.PARTIAL
                poses.append(MarkerPose(m.name, status, T, float(v.rms[h]), leds, timestamp))
                point_index.append(tuple(row[i] for i in leds))
        return Identification(poses, point_index, n_hyp)


_NOT_FOUND = object()
_EYE4 = np.eye(4)
_EYE4.flags.writeable = False


# --- functional entry point ----------------------------------------------------------------

_CACHE: dict[tuple, tuple[list[MarkerGeometry], Identifier]] = {}


def get_identifier(
    markers: Sequence[MarkerGeometry], config: IdentifyConfig | None = None
) -> Identifier:
    """A cached :class:`Identifier` for this marker list (by identity) and config."""
    config = config or IdentifyConfig()
    key = (tuple(id(m) for m in markers), config)
    hit = _CACHE.get(key)
    if hit is not None:
        return hit[1]
    ident = Identifier(markers, config)
    if len(_CACHE) >= 16:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = (list(markers), ident)
    return ident


def identify_markers(
    points_cam: ArrayLike,
    markers: Sequence[MarkerGeometry],
    config: IdentifyConfig | None = None,
    timestamp: float = 0.0,
) -> list[MarkerPose]:
    """Identify ``markers`` among unlabelled points (K, 3) [m] in ``cam``.

    Returns one :class:`MarkerPose` per marker, in the order of ``markers``: ``ok`` (all
    LEDs), ``partial`` (1–2 hidden), ``ambiguous`` (several interpretations fit; no pose)
    or ``missing``.  See the module docstring for the method and the rules.
    """
    return get_identifier(markers, config).run(points_cam, timestamp).poses


__all__ = [
    "BatchFit",
    "Identification",
    "Identifier",
    "IdentifyConfig",
    "NoiseModel",
    "PosePrior",
    "batch_rigid_fit",
    "get_identifier",
    "identify_markers",
    "is_collinear",
    "is_fragile",
]
