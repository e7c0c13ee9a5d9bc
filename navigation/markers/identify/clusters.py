"""The identification's shortcut for the common frame: markers that stand alone.

Part of :class:`navigation.markers.identify.identifier.Identifier` (a mixin: it uses the identifier's marker
tables and gates).  Points linked by distances no longer than a marker's longest
LED-to-LED link (its minimum spanning tree; plus the noise) form clusters — connected
components, at several link levels when the markers' links differ, so that a marker with
short links stands alone even where longer links would merge it with its neighbours.  A
cluster with as many points as a marker has LEDs whose sorted segment lengths match that
marker's, and no other's, is labelled by the LEDs' distance signatures (twin LEDs of a
symmetric pattern: every class-preserving labelling that faces the camera), then fitted
and gated in one batch like any hypothesis (:func:`navigation.markers.batch_fit.batch_rigid_fit`
math, the gates of :class:`navigation.markers.identify.identifier.IdentifyConfig`).  Only a marker with one
passing fit, on points no other passing fit uses, is claimed; everything else is left to
the seed-and-extend search.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from navigation.markers.batch_fit import det_stack, svd_stack
from navigation.markers.geometry import MarkerGeometry
from planning.se3 import Array

if TYPE_CHECKING:  # pragma: no cover - typing only
    from navigation.markers.identify.identifier import IdentifyConfig


class _Verified(NamedTuple):
    """Fitted and gated hypotheses (H of them): marker, LED → point (−1: unused), pose,
    RMS [m], LED count, score of the global choice and whether the gates passed."""

    hj: Array
    corr: Array
    R: Array
    t: Array
    rms: Array
    count: Array
    score: Array
    ok: Array


class ClusterShortcut:
    """Mixin of :class:`navigation.markers.identify.identifier.Identifier`: tables built at construction
    (:meth:`_signatures`, :meth:`_cluster_tables`) and the per-frame :meth:`_clusters`.

    Expects the identifier's ``markers``, ``config``, ``n_max``, ``leds`` (J, n_max, 3),
    ``normals``, ``has_normal`` and ``fragile`` tables.
    """

    markers: list[MarkerGeometry]
    config: IdentifyConfig
    n_max: int
    leds: Array
    normals: Array
    has_normal: Array
    fragile: Array

    def _signatures(self) -> None:
        """Tables of the cluster shortcut: twin LEDs (equal distance signatures, as in a
        mirror-symmetric pattern) and the class-preserving labellings of each marker."""
        J, n_max = len(self.markers), self.n_max
        self.fast = np.ones(J, dtype=bool)
        self.twin_rep = np.zeros((J, n_max), dtype=np.intp)
        class_j: list[int] = []
        class_perm: list[list[int]] = []
        for j, m in enumerate(self.markers):
            n = m.n_leds
            sig = np.sort(m.distances, axis=1)[:, 1:]  # (n, n−1)
            classes: list[list[int]] = []
            for i in range(n):
                for c in classes:
                    if np.allclose(sig[c[0]], sig[i], atol=1e-6):
                        c.append(i)
                        break
                else:
                    classes.append([i])
            for c in classes:
                for i in c:
                    self.twin_rep[j, i] = c[0]
            perms = _class_permutations(n, classes)
            if perms is None or _contained_elsewhere(j, self.markers):
                self.fast[j] = False
                continue
            for perm in perms:
                class_j.append(j)
                class_perm.append(list(perm) + list(range(n, n_max)))
        self.class_j = np.array(class_j, dtype=np.intp)
        self.class_perm = np.array(class_perm, dtype=np.intp).reshape(-1, n_max)

    # --- helpers ----------------------------------------------------------------------

    def _cluster_tables(self) -> None:
        """Tables of the cluster fast path (:meth:`_clusters`)."""
        self.cl_sizes: dict[int, Array] = {}  # cluster size → fast markers of that size
        self.cl_segs: dict[int, Array] = {}  # size → (Jn, n(n−1)/2) sorted segment lengths
        self.cl_sig: dict[int, Array] = {}  # size → (Jn, n, n−1) LED signatures
        self.cl_twins: dict[int, list[int]] = {}  # marker → per LED its twin class
        self.cl_perms: dict[int, list[tuple[int, ...]]] = {}  # class-preserving labellings
        self.cl_chiral: dict[int, tuple[int, int, int, float] | None] = {}
        by_size: dict[int, list[int]] = {}
        links: dict[int, float] = {}
        for j, m in enumerate(self.markers):
            if not self.fast[j]:
                continue
            n = m.n_leds
            D = m.distances
            by_size.setdefault(n, []).append(j)
            self.cl_twins[j] = self.twin_rep[j, :n].tolist()
            self.cl_perms[j] = [tuple(p[:n]) for p in self.class_perm[self.class_j == j].tolist()]
            # longest edge of the LEDs' minimum spanning tree: a marker's LEDs are connected
            # by links no longer than this
            inside, rest, longest = {0}, set(range(1, n)), 0.0
            while rest:
                d, k = min((float(D[a, b]), b) for a in inside for b in rest)
                longest = max(longest, d)
                inside.add(k)
                rest.discard(k)
            links[j] = longest
            # chirality of planar markers with a normal, from the LED triangle of largest area
            self.cl_chiral[j] = None
            if m.normal is not None and m.is_planar:
                L = m.leds
                a, b, c = max(
                    itertools.combinations(range(n), 3),
                    key=lambda t: float(
                        np.linalg.norm(np.cross(L[t[1]] - L[t[0]], L[t[2]] - L[t[0]]))
                    ),
                )
                sign = float(np.sign(np.cross(L[b] - L[a], L[c] - L[a]) @ m.normal))
                self.cl_chiral[j] = (a, b, c, sign)
        for n, js in by_size.items():
            self.cl_sizes[n] = np.array(js, dtype=np.intp)
            self.cl_segs[n] = np.array([self.markers[j].segments() for j in js])
            self.cl_sig[n] = np.array(
                [np.sort(self.markers[j].distances, axis=1)[:, 1:] for j in js]
            )
        # clustering levels [m]: the markers' links grouped within 5 mm, each level the
        # largest link of its group (a marker stands alone at its own level even when a
        # larger level would merge it with its neighbours)
        self.cl_levels: list[float] = []
        first = -1.0  # smallest link of the current group
        for ell in sorted(links.values()):
            if self.cl_levels and ell - first <= 5e-3:
                self.cl_levels[-1] = ell
            else:
                first = ell
                self.cl_levels.append(ell)
        self.cl_link = max(links.values(), default=0.0)
        self.cl_triu = {n: np.triu_indices(n, 1) for n in self.cl_sizes}
        self.centroid_model = np.array(
            [self.leds[j, : m.n_leds].mean(axis=0) for j, m in enumerate(self.markers)]
        )
        self.centred_T = (self.leds - self.centroid_model[:, None, :]).transpose(0, 2, 1).copy()

    def _clusters(
        self,
        P: Array,
        D: Array,
        var_ray: Array,
        s2: Array,
        chosen: dict[int, tuple[_Verified, int] | None],
        claimed: Array,
    ) -> None:
        """Claim markers that stand alone: the common frame's shortcut.

        Points closer than the longest link of any marker (plus the noise) form clusters
        (connected components).  A cluster with as many points as a marker has LEDs, whose
        sorted segment lengths match that marker's and no other's, is labelled by the LEDs'
        distance signatures (twin LEDs of a symmetric pattern: every class-preserving
        labelling that faces the camera), fitted and gated as any hypothesis.  A marker
        matched by one cluster only, with one passing fit, is claimed.  Everything else is
        left to the next stages.
        """
        cfg = self.config
        K = len(P)
        tol2 = cfg.distance_tol_m**2 + cfg.n_sigma**2 * 2.0 * var_ray  # per point, worst case
        slack = float(np.sqrt(tol2.max()))
        A = D <= self.cl_link + slack
        A &= _upper(K)
        ii, jj = A.nonzero()
        levels = self.cl_levels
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
                if len(g) in self.cl_sizes:
                    seen.add(tuple(g))
        if not seen:
            return
        by_size: dict[int, list[tuple[int, ...]]] = {}
        for g in seen:
            by_size.setdefault(len(g), []).append(g)
        Pl: list[list[float]] | None = None
        hyp_j: list[int] = []
        hyp_c: list[list[int]] = []
        n_match: dict[int, int] = {}
        for n, cls in by_size.items():
            idx = np.array(cls)  # (C, n)
            sub = D[idx[:, :, None], idx[:, None, :]]  # (C, n, n)
            tol = np.sqrt(tol2[idx].max(axis=1))  # (C,)
            iu = self.cl_triu[n]
            segs = np.sort(sub[:, iu[0], iu[1]], axis=1)
            ok = np.abs(segs[:, None, :] - self.cl_segs[n][None]).max(axis=2) <= tol[:, None]
            sig = np.sort(sub, axis=2)[:, :, 1:]  # (C, n, n−1) point signatures
            cost = np.abs(sig[:, None, :, None, :] - self.cl_sig[n][None, :, None]).max(axis=4)
            led = cost.argmin(axis=3)  # (C, Jn, n): the LED of each point (the fit checks)
            js = self.cl_sizes[n].tolist()
            for c, (row, g) in enumerate(zip(ok.tolist(), cls)):
                row = [r and js[k] not in chosen for k, r in enumerate(row)]
                if sum(row) != 1:
                    continue
                k = row.index(True)
                j = js[k]
                n_match[j] = n_match.get(j, 0) + 1
                if Pl is None:
                    Pl = P.tolist()
                for pts in self._cluster_labellings(j, list(g), led[c, k].tolist(), Pl):
                    hyp_j.append(j)
                    hyp_c.append(pts)
        by_n: dict[int, list[int]] = {}
        for h, j in enumerate(hyp_j):
            if n_match[j] == 1:
                by_n.setdefault(len(hyp_c[h]), []).append(h)
        passing: list[tuple[int, _Verified, int]] = []  # (marker, fit, row)
        for hs in by_n.values():
            hj = np.array([hyp_j[h] for h in hs], dtype=np.intp)
            v = self._verify_full(P, s2, hj, np.array([hyp_c[h] for h in hs], dtype=np.intp))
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

    def _verify_full(self, P: Array, s2: Array, hj: Array, pts: Array) -> _Verified:
        """Fit and gate hypotheses that use every LED of markers of one size: ``pts``
        (H, n) point of each LED.  The same fit and gates as :meth:`_verify` (without
        re-association or retry), with the model centroids precomputed."""
        cfg = self.config
        H, n = pts.shape
        X = P[pts]  # (H, n, 3)
        cp = X.sum(axis=1) * (1.0 / n)
        U, sv, Vt = svd_stack(self.centred_T[hj, :, :n] @ (X - cp[:, None, :]))
        R = Vt.transpose(0, 2, 1) @ U.transpose(0, 2, 1)
        flip = det_stack(R) < 0
        if flip.any():  # a reflection: flip the axis of the smallest singular value
            V = Vt.transpose(0, 2, 1).copy()
            V[flip, :, 2] *= -1.0
            R[flip] = V[flip] @ U[flip].transpose(0, 2, 1)
        t = cp - (R @ self.centroid_model[hj][:, :, None])[:, :, 0]
        res = X - self.leds[hj, :n] @ R.transpose(0, 2, 1) - t[:, None, :]
        r2 = np.einsum("hnk,hnk->hn", res, res)
        chi2 = r2 / s2[pts]
        rms = np.sqrt(r2.sum(axis=1) * (1.0 / n))
        nrms2 = chi2.sum(axis=1) * (1.0 / n)
        ok = (nrms2 <= cfg.max_nrms**2) & (chi2.max(axis=1) <= cfg.max_chi**2)
        ok &= (sv[:, 1] > cfg.collinear_ratio * sv[:, 0]) & (rms <= cfg.rms_abs_max_m)
        if n < cfg.min_leds:
            ok[:] = False
        elif n == 3:
            ok &= chi2.max(axis=1) <= cfg.max_chi_3**2
        if self.has_normal.any():
            n_cam = (R @ self.normals[hj][:, :, None])[:, :, 0]
            facing = -np.einsum("hk,hk->h", n_cam, cp)
            limit = cfg.min_facing_cos * np.sqrt(np.einsum("hk,hk->h", cp, cp))
            ok &= ~self.has_normal[hj] | (facing > limit)
        if cfg.reject_fragile:
            ok &= ~self.fragile[hj, (1 << n) - 1]
        if n == self.n_max:
            corr = pts
        else:
            corr = np.full((H, self.n_max), -1, dtype=np.intp)
            corr[:, :n] = pts
        score = n - (cfg.rms_weight / cfg.max_nrms) * np.sqrt(nrms2)
        return _Verified(hj, corr, R, t, rms, np.full(H, n, dtype=np.intp), score, ok)

    def _cluster_labellings(
        self, j: int, g: list[int], led: list[int], Pl: list[list[float]]
    ) -> list[list[int]]:
        """LED → point labellings of the cluster ``g`` as marker ``j`` (``led``: the LED whose
        signature each point matches): twins dealt in point order, then every
        class-preserving permutation of the deal, keeping for planar markers with a normal
        those that face the camera."""
        n = len(g)
        twins = self.cl_twins[j]
        deal: dict[int, list[int]] = {}  # twin class → points, in point order
        for a, i in enumerate(led):
            deal.setdefault(twins[i], []).append(g[a])
        base = []
        for i in range(n):
            pts = deal.get(twins[i])
            if not pts:
                return []  # two points took the same LED
            base.append(pts.pop(0))
        chiral = self.cl_chiral[j]
        out = []
        for perm in self.cl_perms[j]:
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
