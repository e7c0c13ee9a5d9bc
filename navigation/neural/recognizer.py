"""The neural marker recognizer (paper III.B.2.b): one camera's blobs → marker candidates.

For each cluster of blobs (:mod:`navigation.neural.clusters`) the network
(:mod:`navigation.neural.model`) gives the marker class or "unknown", a coarse rotation and, per
blob, which LED it is; :mod:`navigation.neural.candidates` turns that into a
:class:`~navigation.neural.candidates.Candidate` with a one-to-one LED correspondence (each LED
at most once, any number of strays).  :class:`NeuralRecognizer` holds the network and its marker
classes and searches a camera's blobs for them: :meth:`~NeuralRecognizer.classify` (given
clusters), :meth:`~NeuralRecognizer.proposals` (every plausible reading, to verify) and
:meth:`~NeuralRecognizer.recognize` (the network's own answer).  The correspondences are what
the exact geometric refinement needs — SVD on triangulated points in stereo
(:mod:`navigation.neural.identify`) or PnP in one camera (:mod:`navigation.neural.monocular`).
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import combinations
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from navigation.neural.candidates import Candidate, NetArrays, assign_leds, run_model, slot_offsets
from navigation.neural.clusters import cluster_blobs, marker_gap, split_longest_edge
from navigation.neural.congruence import congruent_partners
from navigation.neural.features import MAX_POINTS, MIN_POINTS, rays_to_view
from navigation.neural.framecache import FrameCache
from navigation.neural.npnet import FLIP, NumpyNet
from planning.errors import InputError
from planning.se3 import Array, as_array


class NeuralRecognizer:
    """The trained network with its marker classes.

    Parameters
    ----------
    model: a :class:`navigation.neural.model.RecognizerNet`.
    markers: the classes, in the network's order (objects with ``name``, ``leds`` [m],
        ``normal``) — from the weights file.
    min_marker_prob: a cluster is a marker when the probabilities of the marker classes add
        up to at least this (else unknown); it is then read as the most probable marker, whose
        probability is the candidate's ``confidence`` (low when views are congruent).
    backend: ``"numpy"`` (default) runs the network through a numpy copy of the weights
        made here (:class:`~navigation.neural.npnet.NumpyNet`, the same outputs to float32
        rounding, ~3× less per-call overhead; later changes to ``model``'s weights need a new
        recognizer); ``"torch"`` runs ``model`` itself (the reference).  ``self.net`` is what
        :meth:`classify` evaluates.
    """

    def __init__(
        self, model, markers: Sequence, min_marker_prob: float = 0.5, backend: str = "numpy"
    ) -> None:
        if not 0.0 < min_marker_prob < 1.0:
            raise InputError(field="min_marker_prob", value=min_marker_prob, expected="in (0, 1)")
        if backend not in ("numpy", "torch"):
            raise InputError(field="backend", value=backend, expected="'numpy' or 'torch'")
        if model.config.n_markers != len(markers):
            raise InputError(
                field="markers",
                value=f"{len(markers)} markers",
                expected=f"{model.config.n_markers} like the network",
            )
        self.model = model
        self.backend = backend
        self.net = NumpyNet.from_module(model) if backend == "numpy" else model
        self.markers = list(markers)
        self.names = [m.name for m in self.markers]
        self._offsets = slot_offsets(self.markers)
        self.min_marker_prob = float(min_marker_prob)
        self.gap_m = marker_gap(self.markers)  #: blob linking distance [m] (1 LED hidden)
        self._partners = congruent_partners(self.markers)
        self.near = 0.3  #: nearest working distance [m] for the linking distance in pixels
        self.metadata: dict = {}
        self.path: Path | None = None

    @classmethod
    def load(
        cls, path: str | Path | None = None, min_marker_prob: float = 0.5, backend: str = "numpy"
    ) -> NeuralRecognizer:
        """The recognizer of a weights file (default: the shipped one; see :mod:`.modelfile`)."""
        from navigation.neural.modelfile import load_weights

        loaded = load_weights(path)
        rec = cls(loaded.model, loaded.markers, min_marker_prob, backend)
        rec.metadata = loaded.metadata
        rec.path = loaded.path
        return rec

    def marker(self, name: str):
        """The geometry of the class called ``name``."""
        try:
            return self.markers[self.names.index(name)]
        except ValueError:
            raise InputError(field="name", value=name, expected=f"one of {self.names}") from None

    def congruent_with(self, name: str, leds: Sequence[int]) -> set[str]:
        """The other markers with a view congruent to marker ``name`` showing only the LEDs
        ``leds`` (:func:`~navigation.neural.congruence.congruent_views`): from those LEDs alone no
        method can tell these markers apart."""
        c = self.names.index(name)
        bits = int(sum(1 << int(k) for k in leds))
        return {self.names[o] for o in self._partners.get((c, bits), ())}

    def is_congruent(self, name: str, leds: Sequence[int]) -> bool:
        """True when :meth:`congruent_with` is not empty."""
        return bool(self.congruent_with(name, leds))

    def check_markers(self, markers: Sequence, tol: float = 1e-4) -> None:
        """Raise :class:`InputError` unless every marker of ``markers`` is a class of the
        network with the same LEDs (within ``tol`` [m])."""
        for m in markers:
            if m.name not in self.names:
                raise InputError(
                    field="markers",
                    value=m.name,
                    expected=f"a marker the network knows {self.names}",
                )
            mine = np.asarray(self.marker(m.name).leds)
            theirs = np.asarray(m.leds, dtype=np.float64)
            if mine.shape != theirs.shape or np.abs(mine - theirs).max() > tol:
                raise InputError(
                    field=f"markers[{m.name!r}].leds",
                    value="different LED geometry",
                    expected="the geometry the network was trained on (retrain for new designs)",
                )

    def classify(
        self, camera, clusters_px: Sequence[ArrayLike], *, check: bool = True
    ) -> list[Candidate]:
        """Classify clusters given as distorted pixel arrays (each (n, 2), 3 ≤ n ≤ 12).

        ``check=False`` skips the validation of each cluster, for callers passing subsets of
        an already checked blob array (float64 (n, 2), finite, 3 ≤ n ≤ 12)."""
        if check:
            pts = [as_array(c, (None, 2), f"clusters_px[{i}]") for i, c in enumerate(clusters_px)]
            for i, c in enumerate(pts):
                if not MIN_POINTS <= len(c) <= MAX_POINTS:
                    raise InputError(
                        field=f"clusters_px[{i}]",
                        value=f"{len(c)} points",
                        expected=f"{MIN_POINTS} to {MAX_POINTS} blob centroids",
                    )
        else:
            pts = list(clusters_px)
        if not pts:
            return []
        arrays, R_cam_view = self.evaluate([(camera, pts)])
        return [self.candidate(arrays, R_cam_view, i, len(c)) for i, c in enumerate(pts)]

    def evaluate(self, groups: Sequence[tuple]) -> tuple[NetArrays, Array]:
        """The network on the clusters of one or more cameras in one call.

        ``groups``: ``(camera, clusters)`` pairs, each cluster a checked float64 (n, 2) pixel
        array.  Returns the :class:`NetArrays` of all clusters (in order, padded to the largest)
        and their view frames ``R_cam_view`` (M, 3, 3), each in its own camera's frame — the
        input of :meth:`candidate`.  With the numpy backend a cluster's answer does not depend
        on the other clusters of the call, to the bit (torch pads a batch to its largest)."""
        pts = [c for _, clusters in groups for c in clusters]
        lens = np.array([len(c) for c in pts])
        P = int(lens.max())
        mask = np.arange(P)[None, :] < lens[:, None]
        xy = [
            np.asarray(cam.normalize(np.concatenate(cl)), dtype=np.float64)
            for cam, cl in groups
            if len(cl)
        ]
        rays = np.zeros((len(pts), P, 3))
        rays[..., 2] = 1.0
        rays[mask, :2] = np.concatenate(xy)
        q, R_cam_view = rays_to_view(rays, mask)
        return run_model(self.net, q, mask), R_cam_view

    def candidate(self, arrays: NetArrays, R_cam_view: Array, i: int, n: int) -> Candidate:
        """The :meth:`classify` answer of row ``i`` (``n`` points) of :meth:`evaluate`."""
        C = len(self.markers)
        D = np.diag(FLIP)
        Rv = R_cam_view[i]
        R = Rv @ arrays.R_view_marker[i]
        R_alt = Rv @ D @ arrays.R_view_marker[i] @ D
        base = Candidate(
            None,
            C,
            float(arrays.class_prob[i, C]),
            np.arange(n),
            np.full(n, -1),
            R,
            R_alt,
            float(arrays.flip_prob[i]),
            0.0,
            arrays.class_prob[i],
            arrays.slot_logp[i, :n],
        )
        c = int(np.argmax(arrays.class_prob[i, :C]))
        if 1.0 - arrays.class_prob[i, C] < self.min_marker_prob:
            return base
        cand = self._decode(base, c)
        return cand if cand.n_leds >= MIN_POINTS else base

    def _decode(self, cand: Candidate, c: int) -> Candidate:
        """``cand`` read as marker ``c``: one-to-one LED labels by assignment."""
        off = int(self._offsets[c])
        labels, a = assign_leds(cand.slot_logp, off, len(self.markers[c].leds))
        return cand._replace(
            name=self.names[c],
            class_index=c,
            confidence=float(cand.class_prob[c]),
            leds=labels,
            assignment=a,
        )

    def alternatives(self, cand: Candidate, min_prob: float = 0.02) -> list[Candidate]:
        """``cand`` and its readings as the other markers whose class probability is at least
        ``min_prob``, most probable first (the proposals a geometric check then verifies)."""
        C = len(self.markers)
        order = np.argsort(-cand.class_prob[:C])
        out = []
        for c in order:
            if cand.class_prob[c] < min_prob and c != cand.class_index:
                continue
            alt = cand if c == cand.class_index else self._decode(cand, int(c))
            if alt.n_leds >= MIN_POINTS:
                out.append(alt)
        return out

    def clusters(
        self, camera, px: Array, gap_px: float | None = None, max_drop: int = 3
    ) -> list[Array]:
        """Index arrays of the blob clusters of ``px`` (single linkage at ``gap_px``, default
        :func:`~navigation.neural.clusters.default_gap_px` at 0.3 m); clusters larger than the
        biggest marker plus ``max_drop`` strays (two markers side by side) are split at their
        longest spanning-tree edge."""
        if gap_px is None:
            f = max(float(camera.K[0, 0]), float(camera.K[1, 1]))
            gap_px = 1.05 * f * self.gap_m / self.near
        max_leds = max(len(m.leds) for m in self.markers)
        out = []
        for idx in cluster_blobs(px, gap_px):
            parts = [idx]
            while any(len(p) > max_leds + max_drop for p in parts):
                big = max(parts, key=len)
                parts.remove(big)
                parts.extend(p for p in split_longest_edge(px, big) if len(p) >= MIN_POINTS)
            out.extend(parts)
        return out

    def proposals(
        self,
        camera,
        px: ArrayLike,
        gap_px: float | None = None,
        max_drop: int = 3,
        min_leds: int = 4,
        min_prob: float = 0.05,
        drops: Sequence[int] | None = None,
        cache: FrameCache | None = None,
    ) -> list[Candidate]:
        """Every plausible marker reading of every cluster of ``px`` (N, 2) [px], to verify.

        The network answers for *exact* sets (it is trained to call a marker plus strays
        "unknown"), so each cluster is searched RANSAC-like: every subset that drops at most
        ``max_drop`` blobs (≥ ``min_leds`` kept) is classified, in one batch, and read as each
        marker of probability ≥ ``min_prob`` with ≥ ``min_leds`` labelled LEDs (``drops``:
        only subsets dropping these numbers of blobs — to search level by level).  Returned most
        probable first (then most LEDs), ``indices`` into ``px``.  A geometric check — SVD on
        the triangulated points (:mod:`navigation.neural.identify`) or PnP reprojection
        (:mod:`navigation.neural.monocular`) — then takes the first that fits, and drops the
        proposals sharing its blobs.  ``cache``: a :class:`~navigation.neural.framecache.
        FrameCache` shared by the calls of one frame (clusters and readings of blob sets seen
        before are reused; the answer is the same).
        """
        px = as_array(px, (None, 2), "px")
        cache = FrameCache() if cache is None else cache
        drops = range(max_drop + 1) if drops is None else drops
        subsets = []
        for idx in cache.clusters(self, camera, px, gap_px, max_drop):
            n = len(idx)
            for size in sorted({n - d for d in drops if n - d >= min_leds}, reverse=True):
                subsets.extend(idx[list(sub)] for sub in combinations(range(n), size))
        out = []
        for sub, alts in zip(subsets, cache.readings(self, camera, px, subsets, min_prob)):
            for alt in alts:
                if alt.n_leds >= min_leds:
                    out.append(alt._replace(indices=sub[alt.indices]))
        out.sort(key=lambda c: (-c.confidence, -c.n_leds))
        return out

    def recognize(
        self,
        camera,
        px: ArrayLike,
        gap_px: float | None = None,
        max_drop: int = 3,
        min_leds: int = 4,
        subset_confidence: float = 0.9,
    ) -> list[Candidate]:
        """The network's own answer: at most one marker reading per group of blobs, without a
        geometric check.

        Like :meth:`proposals`, but a reading that dropped blobs of its cluster must have
        ``confidence ≥ subset_confidence``; per cluster the reading with the most LEDs, then
        the highest confidence, wins, its blobs are removed and the rest searched again.
        Highest confidence first.  (A cluster of only 3 blobs is never answered as a marker:
        any triangle is an affine image of some LED triangle.)
        """
        px = as_array(px, (None, 2), "px")
        todo = self.clusters(camera, px, gap_px, max_drop)
        found: list[Candidate] = []
        while todo:
            subsets, owner = [], []
            for k, idx in enumerate(todo):
                n = len(idx)
                for size in range(n, max(min_leds, n - max_drop) - 1, -1):
                    for sub in combinations(range(n), size):
                        subsets.append(idx[list(sub)])
                        owner.append(k)
            answers = self.classify(camera, [px[s] for s in subsets]) if subsets else []
            best: dict[int, tuple[tuple[int, float], Candidate]] = {}
            for k, sub, cand in zip(owner, subsets, answers):
                if not cand.is_marker or cand.n_leds < min_leds:
                    continue
                if len(sub) < len(todo[k]) and cand.confidence < subset_confidence:
                    continue
                key = (cand.n_leds, cand.confidence)
                if k not in best or key > best[k][0]:
                    best[k] = (key, cand._replace(indices=sub[cand.indices]))
            nxt = []
            for k, idx in enumerate(todo):
                if k in best:
                    found.append(best[k][1])
                    rest = np.setdiff1d(idx, best[k][1].indices)
                    if len(rest) >= min_leds:
                        nxt.append(rest)
            todo = nxt
        found.sort(key=lambda c: -c.confidence)
        return found

    @staticmethod
    def best_per_marker(candidates: Sequence[Candidate]) -> dict[str, Candidate]:
        """The most confident candidate of each marker name."""
        best: dict[str, Candidate] = {}
        for c in candidates:
            if c.name is not None and (
                c.name not in best or c.confidence > best[c.name].confidence
            ):
                best[c.name] = c
        return best


__all__ = [
    "Candidate",
    "NetArrays",
    "NeuralRecognizer",
    "assign_leds",
    "run_model",
    "slot_offsets",
]
