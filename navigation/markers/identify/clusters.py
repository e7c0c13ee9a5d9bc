"""The identification's shortcut for the common frame: markers that stand alone.

Tables built once per marker set (:func:`cluster_tables`) and one pure function per
frame (:func:`claim_clusters`).  Points linked by distances no longer than a marker's longest
LED-to-LED link (its minimum spanning tree; plus the noise) form clusters — connected
components, at several link levels when the markers' links differ, so that a marker with
short links stands alone even where longer links would merge it with its neighbours.  A
cluster with as many points as a marker has LEDs whose sorted segment lengths match that
marker's, and no other's, is labelled by the LEDs' distance signatures (twin LEDs of a
symmetric pattern: every class-preserving labelling that faces the camera), then fitted
and gated in one batch like any hypothesis (:func:`navigation.markers.identify.verify.verify_full`:
the math of :func:`navigation.markers.batch_fit.batch_rigid_fit`, the gates of
:class:`~navigation.markers.identify.config.IdentifyConfig`).  Only a marker with one
passing fit, on points no other passing fit uses, is claimed; everything else is left to
the seed-and-extend search.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import NamedTuple

import numpy as np

from navigation.markers.geometry import MarkerGeometry
from navigation.markers.identify.config import Chosen, Claims, IdentifyConfig, Verified
from navigation.markers.identify.tables import FrameNoise, MarkerTables, readonly
from navigation.markers.identify.verify import verify_full
from planning.se3 import Array

#: (a, b, c, sign): the LEDs of a planar marker's largest triangle and the sign of
#: ``((b − a) × (c − a)) · normal`` (its chirality)
Chirality = tuple[int, int, int, float]


class ClusterTables(NamedTuple):
    """Tables of the cluster shortcut (:func:`cluster_tables`; read-only).

    Only *fast* markers take the shortcut: those whose twin-LED labellings number at most
    24 and whose segment lengths do not fit inside a larger marker's.

    Attributes:
        sizes: cluster size n → (Jn,) the fast markers with n LEDs.
        segs: n → (Jn, n(n−1)/2) their sorted segment lengths [m].
        sig: n → (Jn, n, n−1) their LEDs' distance signatures (sorted distances) [m].
        triu: n → the strict upper-triangle indices of an (n, n) matrix.
        twins: marker → per LED the first LED of its twin class (equal signatures).
        perms: marker → the class-preserving LED permutations.
        chiral: marker → its :data:`Chirality` (planar markers with a normal) or None.
        levels: the clustering link levels [m], ascending (the markers' longest
            minimum-spanning-tree links grouped within 5 mm).
        link: the largest level [m] (0 without fast markers).
    """

    sizes: Mapping[int, Array]
    segs: Mapping[int, Array]
    sig: Mapping[int, Array]
    triu: Mapping[int, tuple[Array, Array]]
    twins: Mapping[int, tuple[int, ...]]
    perms: Mapping[int, tuple[tuple[int, ...], ...]]
    chiral: Mapping[int, Chirality | None]
    levels: tuple[float, ...]
    link: float


def _twin_classes(m: MarkerGeometry) -> list[list[int]]:
    """``m``'s LEDs grouped by equal distance signature (twins of a symmetric pattern)."""
    sig = np.sort(m.distances, axis=1)[:, 1:]  # (n, n−1)
    classes: list[list[int]] = []
    for i in range(m.n_leds):
        for c in classes:
            if np.allclose(sig[c[0]], sig[i], atol=1e-6):
                c.append(i)
                break
        else:
            classes.append([i])
    return classes


def _longest_link(D: Array) -> float:
    """Longest edge of the minimum spanning tree of the LED distances ``D`` (n, n) [m]:
    a marker's LEDs are connected by links no longer than this."""
    n = len(D)
    inside, rest, longest = {0}, set(range(1, n)), 0.0
    while rest:
        d, k = min((float(D[a, b]), b) for a in inside for b in rest)
        longest = max(longest, d)
        inside.add(k)
        rest.discard(k)
    return longest


def _chirality(m: MarkerGeometry) -> Chirality | None:
    """The chirality of a planar marker with a normal, from its LED triangle of largest
    area (None for other markers)."""
    if m.normal is None or not m.is_planar:
        return None
    L = m.leds
    a, b, c = max(
        itertools.combinations(range(m.n_leds), 3),
        key=lambda t: float(np.linalg.norm(np.cross(L[t[1]] - L[t[0]], L[t[2]] - L[t[0]]))),
    )
    sign = float(np.sign(np.cross(L[b] - L[a], L[c] - L[a]) @ m.normal))
    return (a, b, c, sign)


def cluster_tables(markers: Sequence[MarkerGeometry]) -> ClusterTables:
    """The :class:`ClusterTables` of ``markers`` (marker ``j`` is the index in the list).

    Args:
        markers: the marker geometries (empty: no shortcut).

    Returns:
        The read-only tables.
    """
    twins: dict[int, tuple[int, ...]] = {}
    perms: dict[int, tuple[tuple[int, ...], ...]] = {}
    chiral: dict[int, Chirality | None] = {}
    by_size: dict[int, list[int]] = {}
    links: dict[int, float] = {}
    for j, m in enumerate(markers):
        n = m.n_leds
        classes = _twin_classes(m)
        labellings = _class_permutations(n, classes)
        if labellings is None or _contained_elsewhere(j, markers):
            continue  # not a fast marker
        rep = [0] * n
        for c in classes:
            for i in c:
                rep[i] = c[0]
        by_size.setdefault(n, []).append(j)
        twins[j] = tuple(rep)
        perms[j] = tuple(labellings)
        links[j] = _longest_link(m.distances)
        chiral[j] = _chirality(m)
    sizes = {n: readonly(np.array(js, dtype=np.intp)) for n, js in by_size.items()}
    segs = {n: readonly(np.array([markers[j].segments() for j in js])) for n, js in by_size.items()}
    sig = {
        n: readonly(np.array([np.sort(markers[j].distances, axis=1)[:, 1:] for j in js]))
        for n, js in by_size.items()
    }
    triu = {}
    for n in sizes:
        iu = np.triu_indices(n, 1)
        triu[n] = (readonly(iu[0]), readonly(iu[1]))
    # clustering levels [m]: the markers' links grouped within 5 mm, each level the
    # largest link of its group (a marker stands alone at its own level even when a
    # larger level would merge it with its neighbours)
    levels: list[float] = []
    first = -1.0  # smallest link of the current group
    for ell in sorted(links.values()):
        if levels and ell - first <= 5e-3:
            levels[-1] = ell
        else:
            first = ell
            levels.append(ell)
    return ClusterTables(
        sizes=MappingProxyType(sizes),
        segs=MappingProxyType(segs),
        sig=MappingProxyType(sig),
        triu=MappingProxyType(triu),
        twins=MappingProxyType(twins),
        perms=MappingProxyType(perms),
        chiral=MappingProxyType(chiral),
        levels=tuple(levels),
        link=max(links.values(), default=0.0),
    )


def _components(
    ct: ClusterTables, D: Array, slack: float, K: int
) -> dict[int, list[tuple[int, ...]]]:
    """The clusters of every link level whose size is a fast marker's, by size.

    Points closer than a level (plus ``slack`` [m]) are linked; the components grow level
    by level (union-find over the links sorted by length)."""
    A = D <= ct.link + slack
    A &= _upper(K)
    ii, jj = A.nonzero()
    levels = ct.levels
    if len(levels) > 1:  # edges by length, the components grow level by level
        dl = D[ii, jj]
        order = np.argsort(dl, kind="stable")
        ii, jj = ii[order], jj[order]
        bounds = dl[order].searchsorted([lv + slack for lv in levels], side="right").tolist()
    else:
        bounds = [len(ii)]
    edges = list(zip(ii.tolist(), jj.tolist()))
    lab = list(range(K))
    done = 0
    seen: set[tuple[int, ...]] = set()  # clusters of any level
    for lv, end in enumerate(bounds):
        for a, b in edges[done:end]:  # union-find, roots are the smallest index
            while lab[a] != a:
                a = lab[a]
            while lab[b] != b:
                b = lab[b]
            if a < b:
                lab[b] = a
            elif b < a:
                lab[a] = b
        if end == done and lv:
            continue  # no new link: the same clusters
        done = end
        groups: dict[int, list[int]] = {}
        for i in range(K):
            r = i
            while lab[r] != r:
                r = lab[r]
            groups.setdefault(r, []).append(i)
        for g in groups.values():
            if len(g) in ct.sizes:
                seen.add(tuple(g))
    by_size: dict[int, list[tuple[int, ...]]] = {}
    for g in seen:
        by_size.setdefault(len(g), []).append(g)
    return by_size


def claim_clusters(
    ct: ClusterTables, mt: MarkerTables, cfg: IdentifyConfig, frame: FrameNoise
) -> Claims:
    """Claim markers that stand alone: the common frame's shortcut.

    Points closer than the longest link of any marker (plus the noise) form clusters
    (connected components).  A cluster with as many points as a marker has LEDs, whose
    sorted segment lengths match that marker's and no other's, is labelled by the LEDs'
    distance signatures (twin LEDs of a symmetric pattern: every class-preserving
    labelling that faces the camera), fitted and gated as any hypothesis.  A marker
    matched by one cluster only, with one passing fit whose points no other passing fit
    uses, is claimed.  Everything else is left to the seed-and-extend search.

    Args:
        ct: the cluster tables.
        mt: the marker tables.
        cfg: the identification's configuration (tolerances and gates).
        frame: the frame's points and noise.

    Returns:
        The claimed markers and their points.
    """
    P, D, s2 = frame.P, frame.D, frame.s2
    K = len(P)
    chosen: Chosen = {}
    claimed = np.zeros(K + 1, dtype=bool)
    tol2 = cfg.distance_tol_m**2 + cfg.n_sigma**2 * 2.0 * frame.var_ray  # per point, worst
    slack = float(np.sqrt(tol2.max()))
    by_size = _components(ct, D, slack, K)
    if not by_size:
        return Claims(chosen, claimed)
    Pl: list[list[float]] | None = None
    hyp_j: list[int] = []
    hyp_c: list[list[int]] = []
    n_match: dict[int, int] = {}
    for n, cls in by_size.items():
        idx = np.array(cls)  # (C, n)
        sub = D[idx[:, :, None], idx[:, None, :]]  # (C, n, n)
        tol = np.sqrt(tol2[idx].max(axis=1))  # (C,)
        iu = ct.triu[n]
        segs = np.sort(sub[:, iu[0], iu[1]], axis=1)
        ok = np.abs(segs[:, None, :] - ct.segs[n][None]).max(axis=2) <= tol[:, None]
        sig = np.sort(sub, axis=2)[:, :, 1:]  # (C, n, n−1) point signatures
        cost = np.abs(sig[:, None, :, None, :] - ct.sig[n][None, :, None]).max(axis=4)
        led = cost.argmin(axis=3)  # (C, Jn, n): the LED of each point (the fit checks)
        js = ct.sizes[n].tolist()
        for c, (row, g) in enumerate(zip(ok.tolist(), cls)):
            if sum(row) != 1:
                continue
            k = row.index(True)
            j = js[k]
            n_match[j] = n_match.get(j, 0) + 1
            if Pl is None:
                Pl = P.tolist()
            for pts in _labellings(ct, j, list(g), led[c, k].tolist(), Pl):
                hyp_j.append(j)
                hyp_c.append(pts)
    by_n: dict[int, list[int]] = {}
    for h, j in enumerate(hyp_j):
        if n_match[j] == 1:
            by_n.setdefault(len(hyp_c[h]), []).append(h)
    passing: list[tuple[int, Verified, int]] = []  # (marker, fit, row)
    for hs in by_n.values():
        hj = np.array([hyp_j[h] for h in hs], dtype=np.intp)
        v = verify_full(mt, cfg, P, s2, hj, np.array([hyp_c[h] for h in hs], dtype=np.intp))
        passing += [(hyp_j[hs[p]], v, p) for p in v.ok.nonzero()[0].tolist()]
    # claim a marker with one passing fit whose points no other passing fit uses
    count_j: dict[int, int] = {}
    count_p: dict[int, int] = {}
    for j, v, p in passing:
        count_j[j] = count_j.get(j, 0) + 1
        for q in v.corr[p].tolist():
            count_p[q] = count_p.get(q, 0) + 1
    for j, v, p in passing:
        pts = [q for q in v.corr[p].tolist() if q >= 0]
        if count_j[j] == 1 and all(count_p[q] == 1 for q in pts):
            chosen[j] = (v, p)
            claimed[pts] = True
    return Claims(chosen, claimed)


def _labellings(
    ct: ClusterTables, j: int, g: list[int], led: list[int], Pl: list[list[float]]
) -> list[list[int]]:
    """LED → point labellings of the cluster ``g`` as marker ``j`` (``led``: the LED whose
    signature each point matches): twins dealt in point order, then every
    class-preserving permutation of the deal, keeping for planar markers with a normal
    those that face the camera."""
    n = len(g)
    twins = ct.twins[j]
    deal: dict[int, list[int]] = {}  # twin class → points, in point order
    for a, i in enumerate(led):
        deal.setdefault(twins[i], []).append(g[a])
    base = []
    for i in range(n):
        pts = deal.get(twins[i])
        if not pts:
            return []  # two points took the same LED
        base.append(pts.pop(0))
    chiral = ct.chiral[j]
    out = []
    for perm in ct.perms[j]:
        pts = [base[perm[i]] for i in range(n)]
        if chiral is not None:
            a, b, c, sign = chiral
            (ax, ay, az), (bx, by, bz), (cx, cy, cz) = Pl[pts[a]], Pl[pts[b]], Pl[pts[c]]
            ux, uy, uz, wx, wy, wz = bx - ax, by - ay, bz - az, cx - ax, cy - ay, cz - az
            nx, ny, nz = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
            if sign * (nx * ax + ny * ay + nz * az) >= 0.0:
                continue  # the normal would point away from the camera
        out.append(pts)
    return out


_UPPER = [np.zeros((0, 0), dtype=bool)]


def _upper(K: int) -> Array:
    """(K, K) strict upper-triangle mask (a view of a cached, growing one)."""
    u = _UPPER[0]
    if u.shape[0] < K:
        n = max(K, 2 * u.shape[0], 64)
        u = _UPPER[0] = np.triu(np.ones((n, n), dtype=bool), 1)
    return u[:K, :K]


def _class_permutations(n: int, classes: list[list[int]]) -> list[tuple[int, ...]] | None:
    """All LED permutations that stay within classes of equal distance signature.

    The fast path deals twin LEDs in point order; one of these permutations of that deal
    is the right labelling (and the pattern's symmetries are among them, so the facing
    test can choose).  ``None`` when there are more than 24.
    """
    n_cand = 1
    for c in classes:
        n_cand *= int(np.prod(range(1, len(c) + 1)))
    if n_cand > 24:
        return None
    out = []
    for combo in itertools.product(*(itertools.permutations(c) for c in classes)):
        perm = list(range(n))
        for c, image in zip(classes, combo):
            for i, k in zip(c, image):
                perm[i] = k
        out.append(tuple(perm))
    return out


def _contained_elsewhere(j: int, markers: Sequence[MarkerGeometry]) -> bool:
    """True when marker ``j``'s segment lengths fit inside a larger marker's (within 3 mm):
    a partial view of that marker could then look like a full view of ``j``, which the
    fast path would not notice."""
    mine = markers[j].segments()
    for k, other in enumerate(markers):
        if k == j or other.n_leds <= markers[j].n_leds:
            continue
        theirs = list(other.segments())
        ok = True
        for d in mine:
            close = [x for x in theirs if abs(x - d) <= 3e-3]
            if not close:
                ok = False
                break
            theirs.remove(min(close, key=lambda x: abs(x - d)))
        if ok:
            return True
    return False


__all__ = ["Chirality", "ClusterTables", "claim_clusters", "cluster_tables"]
