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

The common frame takes a shortcut before the search
(:mod:`navigation.markers.identify.clusters`): points linked by distances no longer than a
marker's longest LED-to-LED link form clusters; an isolated cluster congruent with
exactly one marker is labelled by LED distance signatures, fitted and gated in one batch
(several link levels for marker sets whose links differ).  Everything left goes through
the seed-and-extend search above (:mod:`navigation.markers.identify.search`).  The
shortcut claims only what no other interpretation contests, and agrees with the search
(tested).

**Tables, then functions.**  Everything that depends only on the marker set and the
configuration is built once, as read-only tables (:func:`build_tables` →
:class:`IdentifyTables`); a frame is then one pure function of those tables, its points
and the priors (:func:`identify` → :class:`Identification`).  :class:`Identifier` is the
thin object form (it holds the tables; the priors come from the caller, e.g. the
:class:`~navigation.tracking.tracker.Tracker`, which keeps each marker's last pose).
The package's modules are listed in :mod:`navigation.markers.identify`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from navigation.markers.batch_fit import BatchFit, batch_rigid_fit, is_collinear, is_fragile
from navigation.markers.geometry import MarkerGeometry
from navigation.markers.identify.clusters import ClusterTables, claim_clusters, cluster_tables
from navigation.markers.identify.config import Chosen, Identification, IdentifyConfig, NoiseModel
from navigation.markers.identify.prior import PosePrior, check_priors, prior_arrays
from navigation.markers.identify.search import search
from navigation.markers.identify.seeds import SeedTables, seed_tables
from navigation.markers.identify.tables import MarkerTables, frame_noise, marker_tables
from navigation.markers.identify.verify import min_points, refit_without_suspects
from navigation.markers.pose import MarkerPose, MarkerStatus
from planning.errors import InputError
from planning.se3 import Array, as_array


class IdentifyTables(NamedTuple):
    """Everything identification needs of a marker set and a configuration, built once
    (:func:`build_tables`) and never changed (read-only arrays, read-only mappings).

    Attributes:
        config: the tolerances and gates.
        markers: the marker geometries (marker ``j`` is the index here).
        marker_tables: LED geometry, normals, fragile subsets, centred models.
        seed_tables: the LED triangle tables, segment lengths and search radius.
        cluster_tables: the tables of the cluster shortcut (no fast markers: no shortcut).
    """

    config: IdentifyConfig
    markers: tuple[MarkerGeometry, ...]
    marker_tables: MarkerTables
    seed_tables: SeedTables
    cluster_tables: ClusterTables


def build_tables(
    markers: Sequence[MarkerGeometry], config: IdentifyConfig | None = None
) -> IdentifyTables:
    """Compile the identification of ``markers`` under ``config``.

    Args:
        markers: the marker geometries, at least one, with unique names.
        config: tolerances and gates (the defaults when None).

    Returns:
        The read-only tables :func:`identify` runs on.

    Raises:
        InputError: no markers, or two with the same name.
    """
    markers = tuple(markers)
    if not markers:
        raise InputError(field="markers", value="[]", expected="at least one marker")
    names = [m.name for m in markers]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise InputError(field="markers", value=sorted(dup), expected="unique marker names")
    return IdentifyTables(
        config=config or IdentifyConfig(),
        markers=markers,
        marker_tables=marker_tables(markers),
        seed_tables=seed_tables(markers),
        cluster_tables=cluster_tables(markers),
    )


def identify(
    tables: IdentifyTables,
    points_cam: ArrayLike,
    timestamp: float = 0.0,
    *,
    suspect: ArrayLike | None = None,
    prior: Mapping[str, PosePrior] | None = None,
    skip: Sequence[int] = (),
) -> Identification:
    """Identify every marker of ``tables`` among ``points_cam`` (K, 3) [m] in ``cam``.

    The cluster shortcut (:func:`~navigation.markers.identify.clusters.claim_clusters`)
    claims the markers that stand alone; the seed-and-extend search
    (:func:`~navigation.markers.identify.search.search`) takes the rest.

    Args:
        tables: the compiled marker set (:func:`build_tables`).
        points_cam: (K, 3) unlabelled points [m] in ``cam``.
        timestamp: the frame's time [s], copied to the poses.
        suspect: (K,) bools, points whose measurement may be biased (e.g. a spot merged
            with a stray reflection, see :class:`navigation.tracking.tracker.TrackerConfig`).
            They count for recognising a marker but never for its pose: a chosen marker
            using one is refitted without it (``partial``) or, when the rest cannot fix a
            pose (fewer than ``min_leds``, collinear, or failing the gates), reported
            ``ambiguous`` without a pose.
        prior: marker name → :class:`PosePrior` (continuity): among hypotheses that all
            passed the gates, those within the motion bound of their marker's prior (see
            :class:`IdentifyConfig`) get ``prior_bonus`` in the global choice, which
            resolves views that the geometry alone leaves ambiguous.
        skip: indices of markers not to look for (found elsewhere already, e.g. tracked
            in windows, their points left out): reported ``missing``.

    Returns:
        One pose per marker (order of ``tables.markers``), the points of each, and the
        number of hypotheses.

    Raises:
        InputError: malformed ``suspect``, ``prior`` or ``skip``.
        ShapeError: ``points_cam`` not (K, 3) finite.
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
        return _missing(tables.markers, timestamp)
    cfg, mt = tables.config, tables.marker_tables
    J = len(tables.markers)
    skipped = _skip_list(skip, J)
    bad = _suspect_mask(suspect, K)
    priors = check_priors(tables.markers, prior)
    for j in skipped:
        priors.pop(j, None)
    frame = frame_noise(P, cfg.noise)
    if tables.cluster_tables.sizes:
        chosen, claimed = claim_clusters(tables.cluster_tables, mt, cfg, frame)
        for j in skipped:  # not looked for: its claim (and its points) given back
            c = chosen.pop(j, None)
            if c is not None:
                v, h = c
                claimed[[q for q in v.corr[h].tolist() if q >= 0]] = False
    else:
        chosen, claimed = {}, np.zeros(K + 1, dtype=bool)
    free = (~claimed[:K]).nonzero()[0]
    n_hyp = len(chosen)
    n_open = J - len(chosen) - len(skipped)
    pri = None
    if priors and (n_open > 0 or bad is not None):
        pri = prior_arrays(priors, J, cfg)
    if n_open > 0 and len(free) >= min_points(cfg, pri):
        open_markers = np.ones(J, dtype=bool)
        open_markers[list(chosen)] = False
        open_markers[skipped] = False
        if len(free) == K:
            found = search(cfg, mt, tables.seed_tables, frame, open_markers, pri)
            chosen.update(found.chosen)
        else:
            found = search(cfg, mt, tables.seed_tables, frame.subset(free), open_markers, pri)
            for j, c in found.chosen.items():
                if c is None:
                    chosen[j] = None
                else:
                    v, h = c
                    glob = np.where(v.corr >= 0, free[np.maximum(v.corr, 0)], -1)
                    chosen[j] = (v._replace(corr=glob), h)
        n_hyp += found.hypotheses
    if bad is not None:
        chosen = refit_without_suspects(cfg, mt, frame, chosen, bad, pri)
    return _results(tables.markers, chosen, timestamp, n_hyp)


def _missing(markers: Sequence[MarkerGeometry], timestamp: float) -> Identification:
    return Identification(
        [MarkerPose.missing(m.name, timestamp) for m in markers], [() for _ in markers], 0
    )


def _skip_list(skip: Sequence[int], J: int) -> list[int]:
    """``skip`` as a list of distinct marker indices in ``[0, J)``."""
    out = sorted({int(j) for j in skip}) if len(skip) else []
    if out and (out[0] < 0 or out[-1] >= J):
        raise InputError(field="skip", value=list(skip), expected=f"marker indices in [0, {J})")
    return out


def _suspect_mask(suspect: ArrayLike | None, K: int) -> Array | None:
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


def _results(
    markers: Sequence[MarkerGeometry], chosen: Chosen, timestamp: float, n_hyp: int
) -> Identification:
    poses: list[MarkerPose] = []
    point_index: list[tuple[int, ...]] = []
    for j, m in enumerate(markers):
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


class Identifier:
    """Identification compiled for one marker set and one configuration.

    A thin facade over :func:`build_tables` and :func:`identify`: construction builds the
    tables once; :meth:`run` then costs a few dozen vectorised numpy calls per frame.  It
    holds nothing but the tables: continuity priors are passed to each :meth:`run`.

    Args:
        markers: the marker geometries, at least one, with unique names.
        config: tolerances and gates (the defaults when None).

    Raises:
        InputError: no markers, or two with the same name.
    """

    def __init__(
        self, markers: Sequence[MarkerGeometry], config: IdentifyConfig | None = None
    ) -> None:
        self.tables = build_tables(markers, config)

    @property
    def markers(self) -> list[MarkerGeometry]:
        """The marker geometries, in the order of the results."""
        return list(self.tables.markers)

    @property
    def config(self) -> IdentifyConfig:
        """The tolerances and gates."""
        return self.tables.config

    def run(
        self,
        points_cam: ArrayLike,
        timestamp: float = 0.0,
        *,
        suspect: ArrayLike | None = None,
        prior: Mapping[str, PosePrior] | None = None,
        skip: Sequence[int] = (),
    ) -> Identification:
        """Identify every marker among ``points_cam`` (K, 3) [m] in ``cam``.

        Args:
            points_cam: (K, 3) unlabelled points [m] in ``cam``.
            timestamp: the frame's time [s], copied to the poses.
            suspect: (K,) bools, points that may identify a marker but never pose it.
            prior: marker name → :class:`PosePrior` (continuity).
            skip: indices of markers not to look for (reported ``missing``).

        Returns:
            See :func:`identify`.
        """
        return identify(self.tables, points_cam, timestamp, suspect=suspect, prior=prior, skip=skip)


# --- functional entry point ----------------------------------------------------------------

_CACHE: dict[tuple, tuple[list[MarkerGeometry], Identifier]] = {}


def get_identifier(
    markers: Sequence[MarkerGeometry], config: IdentifyConfig | None = None
) -> Identifier:
    """A cached :class:`Identifier` for this marker list (by identity) and config.

    Args:
        markers: the marker geometries.
        config: tolerances and gates (the defaults when None).

    Returns:
        The identifier (built on the first call, at most 16 kept).
    """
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

    See the module docstring for the method and the rules.

    Args:
        points_cam: (K, 3) unlabelled points [m] in ``cam``.
        markers: the marker geometries.
        config: tolerances and gates (the defaults when None).
        timestamp: the frame's time [s].

    Returns:
        One :class:`MarkerPose` per marker, in the order of ``markers``: ``ok`` (all
        LEDs), ``partial`` (1–2 hidden), ``ambiguous`` (several interpretations fit; no
        pose) or ``missing``.
    """
    return get_identifier(markers, config).run(points_cam, timestamp).poses


__all__ = [
    "BatchFit",
    "Identification",
    "Identifier",
    "IdentifyConfig",
    "IdentifyTables",
    "NoiseModel",
    "PosePrior",
    "batch_rigid_fit",
    "build_tables",
    "get_identifier",
    "identify",
    "identify_markers",
    "is_collinear",
    "is_fragile",
]
