"""The seed-and-extend search of the geometric identification (steps 2–5, paper III.B.2).

What the cluster shortcut (:mod:`navigation.markers.identify.clusters`) leaves goes through
:func:`search`, in two stages:

* **Stage A** seeds only from each marker's *primary* triangles (a small set such that
  every view of at least ``max(min(4, n), n − 2)`` of its n LEDs contains one,
  :func:`navigation.markers.identify.seeds.primary_triangles`) and verifies only the
  hypotheses that matched every LED; a passing full fit that no other interpretation
  contests is claimed (:func:`navigation.markers.identify.select.claim_uncontested`).
* **Stage B** runs only if some marker is still unclaimed: all triangles among the
  unclaimed points, partial hypotheses, re-association and the global exclusive choice
  (:func:`navigation.markers.identify.select.select_exclusive`).

A pure function of the tables built once per marker set
(:class:`~navigation.markers.identify.tables.MarkerTables`,
:class:`~navigation.markers.identify.seeds.SeedTables`), the configuration, the frame's
points and noise (:class:`~navigation.markers.identify.tables.FrameNoise`) and the
markers' priors.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from navigation.markers.identify.config import Chosen, Claims, IdentifyConfig
from navigation.markers.identify.prior import PriorArrays
from navigation.markers.identify.seeds import (
    FAR_M,
    DetectedTriangles,
    SeedTables,
    detected_triangles,
    extend_seeds,
    lookup_seeds,
    neighbours,
    segment_tolerances,
)
from navigation.markers.identify.select import claim_uncontested, select_exclusive
from navigation.markers.identify.tables import FrameNoise, MarkerTables
from navigation.markers.identify.verify import min_points, need, verify
from planning.se3 import Array


class SearchResult(NamedTuple):
    """Outcome of :func:`search`.

    Attributes:
        chosen: marker → (verified batch, row) with point indices of the searched frame,
            or None for an ambiguous marker; markers not in it are missing.
        hypotheses: number of hypotheses grown from seeds (both stages).
    """

    chosen: Chosen
    hypotheses: int


def search(
    cfg: IdentifyConfig,
    mt: MarkerTables,
    st: SeedTables,
    frame: FrameNoise,
    open_markers: Array,
    pri: PriorArrays | None = None,
) -> SearchResult:
    """Seed-and-extend search (stages A and B) for the markers in ``open_markers``.

    Args:
        cfg: the identification's configuration.
        mt: the marker tables.
        st: the seed tables of the same markers.
        frame: the points to search and their noise.
        open_markers: (J,) bools, the markers to look for.
        pri: the markers' priors (consistent hypotheses get ``prior_bonus`` and may use
            ``prior_min_leds`` LEDs), or None.

    Returns:
        The markers chosen and the number of hypotheses.
    """
    P, D, s2 = frame.P, frame.D, frame.s2
    K = len(P)
    tol = segment_tolerances(
        P, D, frame.rays, frame.var_ray, frame.var_lat, cfg.distance_tol_m, cfg.n_sigma
    )
    near = D <= st.radius
    tri = detected_triangles(D, tol, near, st.segments)
    if tri is None:
        return SearchResult({}, 0)
    NB = neighbours(near, K)
    Dx = np.full((K + 1, K + 1), FAR_M)
    Dx[:K, :K] = D
    Tx = np.ones((K + 1, K + 1))
    Tx[:K, :K] = tol
    n_hyp = 0
    # stage A: full fits from primary triangles
    claims = Claims({}, np.zeros(K + 1, dtype=bool))
    seeds = lookup_seeds(tri, st.primary, open_markers)
    if seeds is not None:
        hj, corr, anchor = extend_seeds(Dx, Tx, NB, *seeds, K, mt.dist, mt.valid)
        n_hyp += len(hj)
        count0 = (corr >= 0).sum(axis=1)
        full = count0 == mt.n_leds[hj]
        if full.any():
            v = verify(mt, cfg, P, s2, hj[full], corr[full], NB=NB, anchor=anchor[full])
            claims = claim_uncontested(v, hj, corr, count0, K)
    chosen, claimed = claims
    open_markers = open_markers.copy()
    open_markers[list(chosen)] = False
    if not open_markers.any() or int((~claimed[:K]).sum()) < min_points(cfg, pri):
        return SearchResult(chosen, n_hyp)
    # stage B: everything else, on the unclaimed points and markers
    if claimed.any():
        keep = ~np.any(claimed[tri.abc], axis=1)
        tri = DetectedTriangles(tri.abc[keep], tri.s[keep], tri.tol[keep])
        Dx[claimed, :] = FAR_M
        Dx[:, claimed] = FAR_M
        NB = np.where(claimed[NB], K, NB)
    seeds = lookup_seeds(tri, st.all, open_markers)
    if seeds is None:
        return SearchResult(chosen, n_hyp)
    hj, corr, anchor = extend_seeds(Dx, Tx, NB, *seeds, K, mt.dist, mt.valid)
    n_hyp += len(hj)
    keep = (corr >= 0).sum(axis=1) >= need(cfg, pri, hj)
    if not keep.any():
        return SearchResult(chosen, n_hyp)
    v = verify(
        mt,
        cfg,
        P,
        s2,
        hj[keep],
        corr[keep],
        NB=NB,
        anchor=anchor[keep],
        reassociate=cfg.reassociate,
        pri=pri,
    )
    chosen.update(select_exclusive(v, claimed, cfg.tie_margin, cfg.max_search_nodes))
    return SearchResult(chosen, n_hyp)


__all__ = ["SearchResult", "search"]
