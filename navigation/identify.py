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

The LED-count rule (see the analysis in :mod:`navigation.marker_design`): a pose needs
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
:class:`navigation.tracker.Tracker`).  Among hypotheses that passed the gates, those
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
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.distance import cdist

from navigation.batch_fit import BatchFit, batch_rigid_fit, is_collinear, is_fragile
from navigation.identify_clusters import ClusterShortcut, _Verified
from navigation.marker_pose import MarkerPose, MarkerStatus
from navigation.markers import MarkerGeometry
from planning.errors import InputError
from planning.se3 import Array, as_array

# --- configuration -------------------------------------------------------------------------


@dataclass(frozen=True)
class NoiseModel:
    """Triangulation noise of a stereo rig, for tolerances and gates.

    ``σ_lat(Z) = Z·σ_px/f`` across the viewing ray and ``σ_ray(Z) = Z²·√2·σ_px/(f·B)``
    along it (Z = distance from ``rig_center`` [m]); ``led_tolerance_m`` (LED placement
    and centroid bias) is added in quadrature.  Defaults: the simulated Bumblebee2
    (f = 810.8 px, B = 0.12 m, rig centre 0.06 m along +x of ``cam``), 0.1 px centroids.
    """

    focal_px: float = 810.8
    baseline_m: float = 0.12
    centroid_noise_px: float = 0.1
    rig_center: tuple[float, float, float] = (0.06, 0.0, 0.0)
    led_tolerance_m: float = 0.1e-3

    def __post_init__(self) -> None:
        for name in ("focal_px", "baseline_m", "centroid_noise_px"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise InputError(field=f"NoiseModel.{name}", value=v, expected="> 0")
        if not np.isfinite(self.led_tolerance_m) or self.led_tolerance_m < 0:
            raise InputError(
                field="NoiseModel.led_tolerance_m", value=self.led_tolerance_m, expected="≥ 0"
            )

    @classmethod
    def from_rig(cls, rig: object, centroid_noise_px: float = 0.1) -> NoiseModel:
        """Noise model of a ``navigation.camera.StereoRig`` (``left.K``, ``R``, ``T``)."""
        K = np.asarray(rig.left.K, dtype=np.float64)  # type: ignore[attr-defined]
        R = np.asarray(rig.R, dtype=np.float64)  # type: ignore[attr-defined]
        T = np.asarray(rig.T, dtype=np.float64).reshape(3)  # type: ignore[attr-defined]
        right_center = -R.T @ T  # centre of the right camera in cam
        return cls(
            focal_px=float(0.5 * (K[0, 0] + K[1, 1])),
            baseline_m=float(np.linalg.norm(T)),
            centroid_noise_px=centroid_noise_px,
            rig_center=tuple(float(v) for v in 0.5 * right_center),  # type: ignore[arg-type]
        )

    def sigmas(self, points: Array) -> tuple[Array, Array, Array]:
        """Unit viewing rays (K,3) and variances [m²] along (K,) and across (K,) them."""
        v = points - np.asarray(self.rig_center)
        z = np.sqrt(np.einsum("ij,ij->i", v, v))
        rays = v / np.maximum(z, 1e-12)[:, None]
        s_lat = z * self.centroid_noise_px / self.focal_px
        s_ray = z * z * np.sqrt(2.0) * self.centroid_noise_px / (self.focal_px * self.baseline_m)
        tol2 = self.led_tolerance_m**2
        return rays, s_ray**2 + tol2, s_lat**2 + tol2


@dataclass(frozen=True)
class IdentifyConfig:
    """Tolerances of the identification (SI units).

    distance_tol_m: floor of a segment-length tolerance [m] (≈ 1 mm at close range; the
        tolerance grows with the noise model as ``√(floor² + (n_sigma·σ)²)``).
    n_sigma: how many σ of triangulation noise a segment length may be off.
    max_nrms: gate on the fit's normalised RMS residual (residuals divided by the noise
        model's σ per axis; ≈ 1 for a correct fit).  At 0.5 m with 0.1 px it admits a
        metric RMS of ≈ 0.5 mm.
    max_chi / max_chi_3: gate on the largest normalised LED residual (≥ 4 LEDs / 3 LEDs).
    rms_abs_max_m: absolute cap on the metric RMS [m], whatever the noise model says.
    min_leds: fewest LEDs for a pose: 4 by default; 3 allows 3-LED poses (under
        ``max_chi_3``; see the module docstring for why that is not the default).
    min_facing_cos: LEDs must face the camera: ``n_cam · (−p̂) > min_facing_cos``.
    collinear_ratio: a fit with ``sv[1]/sv[0]`` below this is degenerate (LEDs in a line).
    rms_weight, tie_margin: hypothesis score ``LEDs − rms_weight·nrms/max_nrms``; global
        selections within ``tie_margin`` of the best make a marker ambiguous.
    reassociate: re-associate LEDs to points after the first fit, and refit.
    reject_fragile: refuse poses that hinge on one LED (without it the other LEDs are
        collinear, so a stray point on the circle around that line fits as well as the
        LED).  Off by default: with the default designs that refuses every partial view
        and the full L (see :mod:`navigation.marker_design`, "fragile views").
    max_search_nodes: cap on the global selection search.
    prior_translation_m, prior_speed_m_s: a hypothesis is consistent with a marker's
        :class:`PosePrior` when its origin moved at most ``prior_translation_m +
        prior_speed_m_s·age`` [m] ...
    prior_rotation_rad, prior_angular_speed_rad_s: ... and it turned at most
        ``prior_rotation_rad + prior_angular_speed_rad_s·age`` [rad].
    prior_bonus: score bonus [LEDs] of a consistent hypothesis in the global choice.  It
        only breaks ties between hypotheses that all passed the gates (a pose is never
        accepted because it is near the prior); a hypothesis far from its marker's prior
        gets no bonus and must beat its rivals by ``tie_margin`` as without a prior.
    prior_min_leds: fewest LEDs of a hypothesis *consistent with its marker's prior*
        (3 by default: a marker tracked through two lost LEDs, under ``max_chi_3``); an
        inconsistent one, or one without a prior, still needs ``min_leds``.
    """

    noise: NoiseModel = field(default_factory=NoiseModel)
    distance_tol_m: float = 1.0e-3
    n_sigma: float = 4.0
    max_nrms: float = 2.5
    max_chi: float = 4.0
    max_chi_3: float = 3.0
    rms_abs_max_m: float = 2.0e-3
    min_leds: int = 4
    min_facing_cos: float = 0.0
    collinear_ratio: float = 1e-2
    rms_weight: float = 0.5
    tie_margin: float = 0.25
    reassociate: bool = True
    reject_fragile: bool = False
    max_search_nodes: int = 20000
    prior_translation_m: float = 5.0e-3
    prior_speed_m_s: float = 0.5
    prior_rotation_rad: float = float(np.radians(5.0))
    prior_angular_speed_rad_s: float = float(np.radians(180.0))
    prior_bonus: float = 1.0
    prior_min_leds: int = 3

    def __post_init__(self) -> None:
        positive = ("distance_tol_m", "n_sigma", "max_nrms", "max_chi", "max_chi_3")
        for name in (*positive, "rms_abs_max_m"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise InputError(field=f"IdentifyConfig.{name}", value=v, expected="> 0")
        if self.min_leds < 3:
            raise InputError(field="IdentifyConfig.min_leds", value=self.min_leds, expected="≥ 3")
        if self.prior_min_leds < 3:
            raise InputError(
                field="IdentifyConfig.prior_min_leds", value=self.prior_min_leds, expected="≥ 3"
            )
        if not -1.0 <= self.min_facing_cos < 1.0:
            raise InputError(
                field="IdentifyConfig.min_facing_cos",
                value=self.min_facing_cos,
                expected="a cosine in [-1, 1)",
            )
        if self.tie_margin < 0 or self.rms_weight < 0:
            raise InputError(
                field="IdentifyConfig.tie_margin", value=self.tie_margin, expected="≥ 0"
            )
        for name in (
            "prior_translation_m",
            "prior_speed_m_s",
            "prior_rotation_rad",
            "prior_angular_speed_rad_s",
            "prior_bonus",
        ):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise InputError(field=f"IdentifyConfig.{name}", value=v, expected="≥ 0")


class Identification(NamedTuple):
    """Full result of :meth:`Identifier.run`.

    ``poses``: one :class:`MarkerPose` per marker (order of the marker list);
    ``point_index``: per marker, the index into the input points of each LED in
    ``leds_used`` (empty without a pose); ``hypotheses``: number of verified hypotheses.
    """

    poses: list[MarkerPose]
    point_index: list[tuple[int, ...]]
    hypotheses: int


class PosePrior(NamedTuple):
    """What is known of a marker from earlier frames (continuity, see :meth:`Identifier.run`).

    ``T_cam_marker``: its last reported pose [m]; ``age``: time since that pose [s] (≥ 0).
    """

    T_cam_marker: Array
    age: float


class _Prior(NamedTuple):
    """Per-marker priors as arrays: valid (J,), R (J,3,3), t (J,3), bounds (J,) [m] and
    cosines (J,) of the largest rotation."""

    valid: Array
    R: Array
    t: Array
    max_dt: Array
    min_cos: Array


# --- the identifier ------------------------------------------------------------------------

_BIG = 1.0e3  # [m] a "distance" no measured segment matches


class _Table(NamedTuple):
    """Ordered model LED triangles sorted by their first side."""

    j: Array  # (R,) marker
    ikl: Array  # (R, 3) LED indices
    s: Array  # (R, 3) sides |ik|, |kl|, |li| [m]
    s0: Array  # (R,) first side, sorted


class _Tri(NamedTuple):
    """Detected triangles (a < b < c) of matching segments, with their tolerances."""

    abc: Array  # (T, 3)
    s: Array  # (T, 3) sides |ab|, |bc|, |ca| [m]
    tol: Array  # (T, 3)


class Identifier(ClusterShortcut):
    """Identification compiled for one marker set and one configuration.

    Construction builds the distance and triangle tables once; :meth:`run` then costs a
    few dozen vectorised numpy calls per frame.

    Frame by frame: the cluster shortcut (:meth:`_clusters`) claims the markers that stand
    alone; the search (:meth:`_general`) takes the rest, in two stages.  Stage A seeds
    only from each marker's
    *primary* triangles (a small set such that every view with at most
    ``max(1, n − 4)`` hidden LEDs contains one) and verifies only hypotheses that matched
    every LED; a passing full fit that no other interpretation contests is claimed.
    Stage B runs only if some marker is still unclaimed: all triangles among the
    unclaimed points, partial hypotheses, re-association and the global selection.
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
        self.dist = np.full((J, n_max, n_max), _BIG)
        self.normals = np.zeros((J, 3))
        self.has_normal = np.zeros(J, dtype=bool)
        rows_all: list[tuple[float, ...]] = []
        rows_primary: list[tuple[float, ...]] = []
        triangles = {j: _triangles(m) for j, m in enumerate(markers)}
        all_sides = np.array(
            [
                sorted(m.distances[list(t)][:, list(t)][[0, 1, 2], [1, 2, 0]])
                for j, m in enumerate(markers)
                for t in triangles[j]
            ]
        ).reshape(-1, 3)
        for j, m in enumerate(markers):
            n = m.n_leds
            self.leds[j, :n] = m.leds
            self.valid[j, :n] = True
            D = m.distances
            self.dist[j, :n, :n] = D
            if m.normal is not None:
                self.normals[j] = m.normal
                self.has_normal[j] = True
            primary = set(_primary_triangles(m, triangles[j], all_sides))
            for tri in triangles[j]:
                for i, k, l in itertools.permutations(tri):
                    row = (j, i, k, l, D[i, k], D[k, l], D[l, i])
                    rows_all.append(row)
                    if tri in primary:
                        rows_primary.append(row)
        self.table_all = _make_table(rows_all)
        self.table_primary = _make_table(rows_primary)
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
        with a stray reflection, see :class:`navigation.tracker.TrackerConfig`).  They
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
        priors = self._check_prior(prior)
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
        chosen: dict[int, tuple[_Verified, int] | None] = {}
        claimed = np.zeros(K + 1, dtype=bool)
        if self.cl_sizes:
            self._clusters(P, D, var_ray, s2, chosen, claimed)
        free = np.nonzero(~claimed[:K])[0]
        n_hyp = len(chosen)
        pri = None
        if priors and (len(chosen) < len(self.markers) or bad is not None):
            pri = self._prior_arrays(priors)
        if len(chosen) < len(self.markers) and len(free) >= self._min_points(pri):
            rays = v / np.sqrt(z2)[:, None]
            open_markers = np.ones(len(self.markers), dtype=bool)
            open_markers[list(chosen)] = False
            if len(free) == K:
                n_hyp += self._general(P, D, rays, var_ray, var_lat, s2, open_markers, chosen, pri)
            else:
                sub: dict[int, tuple[_Verified, int] | None] = {}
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

    def _min_points(self, pri: _Prior | None) -> int:
        cfg = self.config
        return cfg.min_leds if pri is None else min(cfg.min_leds, cfg.prior_min_leds)

    def _need(self, pri: _Prior | None, hj: Array) -> Array | int:
        """Fewest LEDs of each hypothesis (``prior_min_leds`` for markers with a prior)."""
        cfg = self.config
        if pri is None:
            return cfg.min_leds
        return np.where(pri.valid[hj], min(cfg.min_leds, cfg.prior_min_leds), cfg.min_leds)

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

    def _check_prior(self, prior: Mapping[str, PosePrior] | None) -> dict[int, PosePrior]:
        """Validate ``prior``; returns marker index → prior for the known markers."""
        out: dict[int, PosePrior] = {}
        if not prior:
            return out
        for j, m in enumerate(self.markers):
            p = prior.get(m.name)
            if p is None:
                continue
            if not isinstance(p, PosePrior):
                raise InputError(
                    field=f"prior[{m.name!r}]", value=type(p).__name__, expected="a PosePrior"
                )
            age = float(p.age)
            if not (np.isfinite(age) and age >= 0):
                raise InputError(
                    field=f"prior[{m.name!r}].age", value=p.age, expected="a finite age ≥ 0 [s]"
                )
            T = p.T_cam_marker
            if not (isinstance(T, np.ndarray) and T.shape == (4, 4) and np.isfinite(T).all()):
                as_array(T, (4, 4), f"prior[{m.name!r}].T_cam_marker")  # raises if malformed
            out[j] = p
        return out

    def _prior_arrays(self, priors: dict[int, PosePrior]) -> _Prior:
        """The priors (from :meth:`_check_prior`) as arrays with their motion bounds."""
        cfg = self.config
        J = len(self.markers)
        valid = np.zeros(J, dtype=bool)
        R = np.tile(np.eye(3), (J, 1, 1))
        t = np.zeros((J, 3))
        max_dt = np.zeros(J)
        min_cos = np.ones(J)
        for j, p in priors.items():
            T = np.asarray(p.T_cam_marker, dtype=np.float64)
            age = float(p.age)
            valid[j] = True
            R[j], t[j] = T[:3, :3], T[:3, 3]
            max_dt[j] = cfg.prior_translation_m + cfg.prior_speed_m_s * age
            ang = cfg.prior_rotation_rad + cfg.prior_angular_speed_rad_s * age
            min_cos[j] = np.cos(min(ang, np.pi))
        return _Prior(valid, R, t, max_dt, min_cos)

    def _consistent(self, pri: _Prior, hj: Array, R: Array, t: Array) -> Array:
        """(H,) hypotheses whose pose is within the motion bound of their marker's prior."""
        dt = np.linalg.norm(t - pri.t[hj], axis=1)
        cos = (np.einsum("hij,hij->h", pri.R[hj], R) - 1.0) * 0.5
        return pri.valid[hj] & (dt <= pri.max_dt[hj]) & (cos >= pri.min_cos[hj])

    def _unpose_suspect(
        self,
        P: Array,
        s2: Array,
        chosen: dict[int, tuple[_Verified, int] | None],
        bad: Array,
        pri: _Prior | None,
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
        chosen: dict[int, tuple[_Verified, int] | None],
        pri: _Prior | None = None,
    ) -> int:
        """Seed-and-extend search (stages A and B) for the markers in ``open_markers``.

        Fills ``chosen`` (point indices local to ``P``); returns the number of hypotheses.
        ``pri``: the markers' priors (the consistent hypotheses get ``prior_bonus``).
        """
        cfg = self.config
        K = len(P)
        tol = self._tolerances(P, D, rays, var_ray, var_lat)
        near = D <= self.radius
        tri = self._detected_triangles(D, tol, near, K)
        if tri is None:
            return 0
        NB = self._neighbours(near, K)
        Dx = np.full((K + 1, K + 1), _BIG)
        Dx[:K, :K] = D
        Tx = np.ones((K + 1, K + 1))
        Tx[:K, :K] = tol
        claimed = np.zeros(K + 1, dtype=bool)
        n_hyp = 0
        # stage A: full fits from primary triangles
        seeds = self._lookup(tri, self.table_primary, open_markers)
        if seeds is not None:
            hj, corr, anchor = self._extend(Dx, Tx, NB, *seeds, K)
            n_hyp += len(hj)
            count0 = (corr >= 0).sum(axis=1)
            full = count0 == self.n_leds[hj]
            if full.any():
                v = self._verify(P, s2, NB, hj[full], corr[full], anchor[full], False)
                self._claim(v, hj, corr, count0, K, chosen, claimed)
        open_markers = open_markers.copy()
        open_markers[list(chosen)] = False
        if not open_markers.any() or int((~claimed[:K]).sum()) < self._min_points(pri):
            return n_hyp
        # stage B: everything else, on the unclaimed points and markers
        if claimed.any():
            keep = ~np.any(claimed[tri.abc], axis=1)
            tri = _Tri(tri.abc[keep], tri.s[keep], tri.tol[keep])
            Dx[claimed, :] = _BIG
            Dx[:, claimed] = _BIG
            NB = np.where(claimed[NB], K, NB)
        seeds = self._lookup(tri, self.table_all, open_markers)
        if seeds is None:
            return n_hyp
        hj, corr, anchor = self._extend(Dx, Tx, NB, *seeds, K)
        n_hyp += len(hj)
        keep = (corr >= 0).sum(axis=1) >= self._need(pri, hj)
        if not keep.any():
            return n_hyp
        v = self._verify(P, s2, NB, hj[keep], corr[keep], anchor[keep], cfg.reassociate, pri)
        passing = [int(p) for p in np.nonzero(v.ok)[0] if not claimed[v.corr[p]].any()]
        seen: set[tuple[int, ...]] = set()
        uniq: list[int] = []
        for p in passing:  # unique (marker, correspondence) after re-association
            key = (int(v.hj[p]), *v.corr[p].tolist())
            if key not in seen:
                seen.add(key)
                uniq.append(p)
        if uniq:
            picks = _select(
                [int(v.hj[p]) for p in uniq],
                [_mask(v.corr[p]) for p in uniq],
                [float(v.score[p]) for p in uniq],
                [(v.R[p], v.t[p]) for p in uniq],
                cfg.tie_margin,
                cfg.max_search_nodes,
            )
            for j, c in picks.items():
                chosen[j] = None if c == -1 else (v, uniq[c])
        return n_hyp

    # --- stages -------------------------------------------------------------------------

    def _tolerances(self, P: Array, D: Array, rays: Array, var_ray: Array, var_lat: Array) -> Array:
        """(K, K) segment-length tolerances: both error ellipsoids projected on the segment."""
        cfg = self.config
        G = P @ rays.T
        g = np.diagonal(G)
        proj = (G.T - G) + (g[None, :] - g[:, None])  # 2 × (p_b − p_a)·mean ray
        Dn = D.copy()
        np.fill_diagonal(Dn, 1.0)
        c2 = np.square(proj / Dn) * 0.25
        np.minimum(c2, 1.0, out=c2)
        vr = var_ray[:, None] + var_ray[None, :]
        vl = var_lat[:, None] + var_lat[None, :]
        return np.sqrt(cfg.distance_tol_m**2 + cfg.n_sigma**2 * (vl + (vr - vl) * c2))

    def _detected_triangles(self, D: Array, tol: Array, near: Array, K: int) -> _Tri | None:
        """Triangles (a < b < c) whose three sides all match some model segment."""
        segs = self.segments
        if len(segs) > 1:
            pos = np.clip(np.searchsorted(segs, D), 1, len(segs) - 1)
            gap = np.minimum(np.abs(D - segs[pos - 1]), np.abs(D - segs[pos]))
        else:
            gap = np.abs(D - segs[0])
        compat = near & (gap <= tol)
        np.fill_diagonal(compat, False)
        ea, eb = np.nonzero(np.triu(compat, 1))
        if len(ea) == 0:
            return None
        third = compat[ea] & compat[eb]
        third &= np.arange(K)[None, :] > eb[:, None]
        te, tc = np.nonzero(third)
        if len(te) == 0:
            return None
        ta, tb = ea[te], eb[te]
        abc = np.stack([ta, tb, tc], axis=1)
        sides = np.stack([D[ta, tb], D[tb, tc], D[tc, ta]], axis=1)
        tols = np.stack([tol[ta, tb], tol[tb, tc], tol[tc, ta]], axis=1)
        return _Tri(abc, sides, tols)

    def _lookup(
        self, tri: _Tri, table: _Table, markers: Array | None = None
    ) -> tuple[Array, Array, Array] | None:
        """Seeds: (marker, model LEDs (S,3), points (S,3)) of congruent triangle pairs."""
        if len(tri.abc) == 0 or len(table.j) == 0:
            return None
        s0, t0 = tri.s[:, 0], tri.tol[:, 0]
        lo = np.searchsorted(table.s0, s0 - t0, side="left")
        hi = np.searchsorted(table.s0, s0 + t0, side="right")
        cnt = hi - lo
        total = int(cnt.sum())
        if total == 0:
            return None
        rep = np.repeat(np.arange(len(s0)), cnt)
        row = np.arange(total) + np.repeat(lo - (np.cumsum(cnt) - cnt), cnt)
        ok = np.all(np.abs(table.s[row, 1:] - tri.s[rep, 1:]) <= tri.tol[rep, 1:], axis=1)
        if markers is not None:
            ok &= markers[table.j[row]]
        if not ok.any():
            return None
        rep, row = rep[ok], row[ok]
        return table.j[row], table.ikl[row], tri.abc[rep]

    def _neighbours(self, near: Array, K: int) -> Array:
        """(K, Nb) indices of the points within ``radius`` of each point, padded with K."""
        r, c = np.nonzero(near)
        counts = np.bincount(r, minlength=K)
        start = np.cumsum(counts) - counts
        out = np.full((K, int(counts.max())), K, dtype=np.intp)
        out[r, np.arange(len(r)) - start[r]] = c
        return out

    def _extend(
        self,
        Dx: Array,
        Tx: Array,
        NB: Array,
        sj: Array,
        sikl: Array,
        sabc: Array,
        K: int,
    ) -> tuple[Array, Array, Array]:
        """Grow each seed to all LEDs of its marker by distances, then dedupe.

        ``Dx``/``Tx``: (K+1, K+1) distances/tolerances with a sentinel row K.  Returns
        marker (H,), correspondence (H, n_max) (point index or −1) and the seed's anchor
        point (H,).
        """
        cand = NB[sabc[:, 0]]  # (S, Nb)
        err = np.zeros((len(sj), self.n_max, cand.shape[1]))
        good = np.ones(err.shape, dtype=bool)
        for q in range(3):
            pts = sabc[:, q : q + 1]
            e = np.abs(Dx[pts, cand][:, None, :] - self.dist[sj, sikl[:, q]][:, :, None])
            e /= Tx[pts, cand][:, None, :]
            err += e
            good &= e <= 1.0
        err[~good] = np.inf
        best = err.argmin(axis=2)
        rows = np.arange(len(sj))[:, None]
        bestval = err[rows, np.arange(self.n_max)[None, :], best]
        pick = cand[rows, best]
        corr = np.where(np.isfinite(bestval) & self.valid[sj] & (pick < K), pick, -1)
        corr = _resolve_duplicates(corr, bestval)
        first = _unique_rows(sj, corr, K)
        return sj[first], corr[first], sabc[first, 0]

    def _fit(self, P: Array, s2: Array, hj: Array, corr: Array) -> tuple[BatchFit, Array, Array]:
        """Batched fit of hypotheses; returns the fit, χ² per LED and the LEDs used."""
        valid = corr >= 0
        Px = np.vstack([P, np.zeros((1, 3))])  # index −1 → the zero row
        if valid.all():
            fit = batch_rigid_fit(self.leds[hj], Px[corr])
        else:
            fit = batch_rigid_fit(self.leds[hj], Px[corr], valid.astype(np.float64))
        r = fit.residuals  # zero on unused rows
        chi2 = np.einsum("hnk,hnk->hn", r, r) / np.append(s2, 1.0)[corr]
        return fit, chi2, valid

    def _verify(
        self,
        P: Array,
        s2: Array,
        NB: Array | None,
        hj: Array,
        corr: Array,
        anchor: Array | None,
        reassociate: bool,
        pri: _Prior | None = None,
        retry: bool = True,
    ) -> _Verified:
        """Fit, optionally re-associate and refit, and gate a batch of hypotheses; with
        ``retry``, a failing hypothesis is refitted once without its worst LED."""
        cfg = self.config
        fit, chi2, w = self._fit(P, s2, hj, corr)
        R, t, rms, sv, cen = fit.R, fit.t, fit.rms, fit.sv, fit.centroid
        if reassociate and NB is not None and anchor is not None:
            K = len(P)
            cand = NB[anchor]  # (H, Nb)
            Px = np.vstack([P, np.full((1, 3), _BIG)])
            pred = np.einsum("hij,hnj->hni", R, self.leds[hj]) + t[:, None, :]
            d = Px[cand][:, None, :, :] - pred[:, :, None, :]  # (H, n_max, Nb, 3)
            c2 = np.einsum("hnbk,hnbk->hnb", d, d) / np.append(s2, 1.0)[cand][:, None, :]
            best = c2.argmin(axis=2)
            rows = np.arange(len(hj))[:, None]
            bval = c2[rows, np.arange(self.n_max)[None, :], best]
            hit = (bval <= cfg.max_chi**2) & self.valid[hj] & (cand[rows, best] < K)
            new = _resolve_duplicates(np.where(hit, cand[rows, best], -1), bval)
            # a poor first fit (one LED far off) re-associates badly: never lose LEDs here,
            # the outlier retry below drops the worst one instead
            changed = np.any(new != corr, axis=1) & (
                (new >= 0).sum(axis=1) >= (corr >= 0).sum(axis=1)
            )
            if changed.any():
                corr = np.where(changed[:, None], new, corr)
                f2, c22, w2 = self._fit(P, s2, hj[changed], corr[changed])
                R, t, rms, sv, cen = R.copy(), t.copy(), rms.copy(), sv.copy(), cen.copy()
                R[changed], t[changed], rms[changed], sv[changed] = f2.R, f2.t, f2.rms, f2.sv
                cen[changed] = f2.centroid
                chi2, w = chi2.copy(), w.copy()
                chi2[changed], w[changed] = c22, w2
        v = self._gate(P, hj, corr, R, t, rms, sv, chi2, w, pri, cen)
        # one outlier (e.g. a centroid biased by a stray reflection merged with the spot):
        # drop the worst LED and refit, if enough LEDs remain
        if not retry:
            return v
        retry = np.nonzero(~v.ok & (v.count > self._need(pri, hj)))[0]
        if len(retry):
            c2 = corr[retry].copy()
            c2[np.arange(len(retry)), chi2[retry].argmax(axis=1)] = -1
            f2, chi22, w2 = self._fit(P, s2, hj[retry], c2)
            v2 = self._gate(
                P, hj[retry], c2, f2.R, f2.t, f2.rms, f2.sv, chi22, w2, pri, f2.centroid
            )
            better = v2.ok
            if better.any():
                rows = retry[better]
                v = _Verified(*(np.array(a) for a in v))
                for field_v, field_v2 in zip(v, v2):
                    field_v[rows] = field_v2[better]
        return v

    def _gate(
        self,
        P: Array,
        hj: Array,
        corr: Array,
        R: Array,
        t: Array,
        rms: Array,
        sv: Array,
        chi2: Array,
        w: Array,
        pri: _Prior | None = None,
        centroid: Array | None = None,
    ) -> _Verified:
        """Apply the acceptance tests to fitted hypotheses (see :class:`IdentifyConfig`).

        ``w``: (H, n) LEDs used (bools); ``centroid``: (H, 3) centroid of their points
        (computed when not given).  With priors, a hypothesis consistent with its marker's
        prior needs only ``prior_min_leds`` LEDs and scores ``prior_bonus`` more."""
        cfg = self.config
        count = w.sum(axis=1)
        cnt = np.maximum(count, 1)
        nrms2 = chi2.sum(axis=1) / cnt
        maxchi2 = chi2.max(axis=1)
        cons = None if pri is None else self._consistent(pri, hj, R, t)
        ok = count >= cfg.min_leds
        if cons is not None:
            ok |= cons & (count >= cfg.prior_min_leds)
        ok &= sv[:, 1] > cfg.collinear_ratio * sv[:, 0]
        ok &= nrms2 <= cfg.max_nrms**2
        if cfg.min_leds > 3 and cons is None:
            ok &= maxchi2 <= cfg.max_chi**2
        else:
            ok &= maxchi2 <= np.where(count <= 3, cfg.max_chi_3**2, cfg.max_chi**2)
        ok &= rms <= cfg.rms_abs_max_m
        # LED facing: the marker normal must point toward the camera
        if self.has_normal.any():
            if centroid is None:
                Px = np.vstack([P, np.zeros((1, 3))])
                centroid = (w[:, None, :].astype(np.float64) @ Px[corr])[:, 0] / cnt[:, None]
            n_cam = (R @ self.normals[hj][:, :, None])[:, :, 0]
            facing = -np.einsum("hk,hk->h", n_cam, centroid)
            limit = cfg.min_facing_cos * np.sqrt(np.einsum("hk,hk->h", centroid, centroid))
            ok &= ~self.has_normal[hj] | (facing > limit)
        if cfg.reject_fragile:
            ok &= ~self.fragile[hj, w @ self._bits]
        score = count - (cfg.rms_weight / cfg.max_nrms) * np.sqrt(nrms2)
        if cons is not None:
            score = score + cfg.prior_bonus * cons
        return _Verified(hj, corr, R, t, rms, count.astype(np.intp), score, ok)

    def _claim(
        self,
        v: _Verified,
        hj: Array,
        corr: Array,
        count0: Array,
        K: int,
        chosen: dict[int, tuple[_Verified, int] | None],
        claimed: Array,
    ) -> None:
        """Claim each passing full fit that nothing contests (see the class docstring)."""
        passing = np.nonzero(v.ok)[0]
        if len(passing) == 0:
            return
        pc = v.corr[passing]
        pinc = np.zeros((len(passing), K + 1), dtype=np.int32)
        pinc[np.arange(len(passing))[:, None], pc] = 1
        pinc[:, K] = 0
        overlap_full = (pinc @ pinc.T) > 0
        pj = v.hj[passing]
        # rivals: another marker's hypothesis matching at least as many LEDs
        big = np.nonzero(count0 >= int(v.count[passing].min()))[0]
        rinc = np.zeros((len(big), K + 1), dtype=np.int32)
        rinc[np.arange(len(big))[:, None], corr[big]] = 1
        rinc[:, K] = 0
        rival = ((pinc @ rinc.T) > 0) & (hj[big][None, :] != pj[:, None])
        rival &= count0[big][None, :] >= v.count[passing][:, None]
        same_marker = pj[:, None] == pj[None, :]
        contested = (overlap_full.sum(axis=1) > 1) | (same_marker.sum(axis=1) > 1)
        contested |= rival.any(axis=1)
        for a in np.nonzero(~contested)[0]:
            chosen[int(pj[a])] = (v, int(passing[a]))
            claimed |= pinc[a].astype(bool)

    def _results(
        self, chosen: dict[int, tuple[_Verified, int] | None], timestamp: float, n_hyp: int
    ) -> Identification:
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
                T = np.eye(4)
                T[:3, :3] = v.R[h]
                T[:3, 3] = v.t[h]
                status = MarkerStatus.OK if len(leds) == m.n_leds else MarkerStatus.PARTIAL
                poses.append(MarkerPose(m.name, status, T, float(v.rms[h]), leds, timestamp))
                point_index.append(tuple(row[i] for i in leds))
        return Identification(poses, point_index, n_hyp)


_NOT_FOUND = object()


def _triangles(m: MarkerGeometry) -> list[tuple[int, int, int]]:
    """Unordered LED triangles of ``m`` that are not nearly collinear."""
    D = m.distances
    out = []
    for tri in itertools.combinations(range(m.n_leds), 3):
        p = m.leds[list(tri)]
        area2 = np.linalg.norm(np.cross(p[1] - p[0], p[2] - p[0]))
        i, k, l = tri
        if area2 >= 0.05 * max(D[i, k], D[k, l], D[l, i]) ** 2:
            out.append(tri)
    return out


def _primary_triangles(
    m: MarkerGeometry, tris: list[tuple[int, int, int]], all_sides: Array
) -> list[tuple[int, int, int]]:
    """A small set of triangles such that every view of ``m`` with at least
    ``max(min(4, n), n − 2)`` LEDs contains one (greedy set cover; distinctive and
    well-shaped triangles first)."""
    n = m.n_leds
    size = max(min(4, n), n - 2)
    views = [set(v) for v in itertools.combinations(range(n), size)]
    D = m.distances

    def rank(tri: tuple[int, int, int]) -> tuple[float, float]:
        i, k, l = tri
        sides = np.sort([D[i, k], D[k, l], D[l, i]])
        twins = int(np.sum(np.all(np.abs(all_sides - sides) < 1e-3, axis=1)))
        return (twins, -sides[0])

    order = sorted(tris, key=rank)
    chosen: list[tuple[int, int, int]] = []
    uncovered = [v for v in views if any(set(t) <= v for t in tris)]
    while uncovered:
        best = max(order, key=lambda t: sum(set(t) <= v for v in uncovered))
        chosen.append(best)
        uncovered = [v for v in uncovered if not set(best) <= v]
    return chosen


def _make_table(rows: list[tuple[float, ...]]) -> _Table:
    tab = np.array(rows, dtype=np.float64).reshape(-1, 7)
    tab = tab[np.argsort(tab[:, 4], kind="stable")]
    return _Table(
        tab[:, 0].astype(np.intp),
        tab[:, 1:4].astype(np.intp),
        tab[:, 4:7],
        np.ascontiguousarray(tab[:, 4]),
    )


def _unique_rows(j: Array, corr: Array, K: int) -> Array:
    """Indices of the first occurrence of each distinct (marker, correspondence) row."""
    base = K + 2
    n = corr.shape[1]
    if (int(j.max()) + 1) * float(base) ** n < 2.0**62:
        key = j.astype(np.int64)
        for c in range(n):
            key = key * base + (corr[:, c] + 1)
        _, first = np.unique(key, return_index=True)
    else:
        _, first = np.unique(np.column_stack([j, corr]), axis=0, return_index=True)
    return np.sort(first)


def _resolve_duplicates(corr: Array, cost: Array) -> Array:
    """Where two LEDs of a row took the same point, keep the cheaper one (set others −1)."""
    srt = np.sort(corr, axis=1)
    dup_rows = np.nonzero(np.any((srt[:, 1:] == srt[:, :-1]) & (srt[:, 1:] >= 0), axis=1))[0]
    if len(dup_rows) == 0:
        return corr
    corr = corr.copy()
    for r in dup_rows:
        seen: dict[int, int] = {}
        for i in np.argsort(cost[r], kind="stable"):
            p = int(corr[r, i])
            if p < 0:
                continue
            if p in seen:
                corr[r, i] = -1
            else:
                seen[p] = int(i)
    return corr


def _mask(row: Array) -> int:
    m = 0
    for p in row.tolist():
        if p >= 0:
            m |= 1 << p
    return m


def _same_pose(R1: Array, t1: Array, R2: Array, t2: Array) -> bool:
    cos = (np.trace(R1.T @ R2) - 1.0) / 2.0
    return bool(cos > np.cos(np.radians(2.0)) and np.linalg.norm(t1 - t2) < 2e-3)


def _select(
    hj: list[int],
    masks: list[int],
    score: list[float],
    poses: list[tuple[Array, Array]],
    margin: float,
    max_nodes: int,
) -> dict[int, int]:
    """Choose non-conflicting hypotheses (one per marker, no shared point).

    Returns marker → hypothesis index, or −1 for ambiguous; markers not in the dict are
    missing.  Maximises the total score; markers whose choice differs between selections
    within ``margin`` of the best are ambiguous.
    """
    by_marker: dict[int, list[int]] = {}
    for h, j in enumerate(hj):
        by_marker.setdefault(j, []).append(h)
    for lst in by_marker.values():
        lst.sort(key=lambda h: -score[h])
    # fast path: every marker's best is clearly best and the bests share no point
    fast = True
    used = 0
    for lst in by_marker.values():
        b = lst[0]
        if (len(lst) > 1 and score[lst[1]] > score[b] - margin) or (masks[b] & used):
            fast = False
            break
        used |= masks[b]
    if fast:
        return {j: lst[0] for j, lst in by_marker.items()}
    # exact search (small): depth-first over markers, best first, with an upper bound
    order = sorted(by_marker, key=lambda j: -score[by_marker[j][0]])
    ub = [0.0] * (len(order) + 1)
    for i in range(len(order) - 1, -1, -1):
        ub[i] = ub[i + 1] + max(0.0, score[by_marker[order[i]][0]])
    best_total = [-np.inf]
    solutions: list[tuple[float, tuple[int | None, ...]]] = []
    nodes = [0]
    current: list[int | None] = []

    def dfs(level: int, total: float, used_mask: int) -> None:
        nodes[0] += 1
        if nodes[0] > max_nodes:
            return
        if total + ub[level] < best_total[0] - margin:
            return
        if level == len(order):
            solutions.append((total, tuple(current)))
            best_total[0] = max(best_total[0], total)
            return
        for h in by_marker[order[level]]:
            if masks[h] & used_mask:
                continue
            current.append(h)
            dfs(level + 1, total + score[h], used_mask | masks[h])
            current.pop()
        current.append(None)
        dfs(level + 1, total, used_mask)
        current.pop()

    dfs(0, 0.0, 0)
    near_best = [s for tot, s in solutions if tot >= best_total[0] - margin]
    out: dict[int, int] = {}
    for pos, j in enumerate(order):
        picks = [s[pos] for s in near_best]
        first = picks[0]
        same = all(
            (p is None and first is None)
            or (
                p is not None
                and first is not None
                and (p == first or _same_pose(*poses[p], *poses[first]))
            )
            for p in picks
        )
        if not same:
            out[j] = -1
        elif first is not None:
            out[j] = max((p for p in picks if p is not None), key=lambda h: score[h])
    return out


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
