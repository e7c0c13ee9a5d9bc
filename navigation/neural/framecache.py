"""Per-frame memo of the neural recognizer's work (clusters, network readings).

Within one frame :func:`navigation.neural.identify.identify_neural` asks the recognizer for
proposals several times — per camera, per drop level of the stray subset search, and again on
the remaining blobs after each pose is found — and :func:`~navigation.neural.monocular.
monocular_poses` clusters the same blobs again.  The clusters of a blob set and the network's
reading of a blob subset are pure functions of the blob coordinates [px] (and of the camera
whose pixels they are), so a :class:`FrameCache` keeps them, keyed by the exact coordinates:
a subset seen before is not sent through the network again, and the answers are exactly those
of a fresh call (the network's answer for a cluster does not depend on the other clusters of
the call, :func:`navigation.neural.npnet.predict`).  :meth:`FrameCache.prefetch` sends the
whole clusters of the other camera along with the first camera's when they share a forward
pass (one call's fixed cost instead of one per camera); their answers are decoded only when
asked for.  One cache serves one frame (it holds the cameras it saw, so their ids stay valid);
nothing in it outlives the frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from planning.se3 import Array


class FrameCache:
    """Memo of one frame: clusters per blob set, network answers and readings per blob subset,
    and any pure per-frame result a caller files under its own key (:attr:`memo`)."""

    def __init__(self) -> None:
        self._cameras: dict[int, Any] = {}
        self._clusters: dict[tuple, list[Array]] = {}
        self._rows: dict[tuple, tuple] = {}  # subset → (NetArrays, R_cam_view, row, n)
        self._readings: dict[tuple, list] = {}  # (subset, min_prob) → readings
        self.memo: dict[tuple, Any] = {}  #: caller-keyed results (e.g. the stereo SVD checks)
        self.evaluated = 0  #: blob subsets sent through the network
        self.calls = 0  #: network calls

    def _key(self, camera, px: Array) -> tuple:
        self._cameras.setdefault(id(camera), camera)
        px = np.ascontiguousarray(px, dtype=np.float64)
        return (id(camera), px.shape, px.tobytes())

    def clusters(self, recognizer, camera, px: Array, gap_px, max_drop: int) -> list[Array]:
        """``recognizer.clusters(camera, px, gap_px, max_drop)``, computed once per blob set."""
        key = (*self._key(camera, px), gap_px, max_drop)
        if key not in self._clusters:
            self._clusters[key] = recognizer.clusters(camera, px, gap_px, max_drop)
        return self._clusters[key]

    def _evaluate(self, recognizer, requests: Sequence[tuple]) -> None:
        """Network answers, in one call, of every blob subset of ``requests`` — ``(camera,
        [(key, pixels), ...])`` — not known yet."""
        groups, keys = [], []
        for camera, items in requests:
            todo: dict[tuple, Array] = {}
            for k, pts in items:
                if k not in self._rows and k not in todo:
                    todo[k] = pts
            if todo:
                groups.append((camera, list(todo.values())))
                keys.extend(todo)
        if not keys:
            return
        arrays, R_cam_view = recognizer.evaluate(groups)
        self.calls += 1
        self.evaluated += len(keys)
        for i, k in enumerate(keys):
            self._rows[k] = (arrays, R_cam_view, i, k[1][0])

    def _items(self, camera, px: Array, subsets: Sequence[Array]) -> list[tuple]:
        pts = [px[s] for s in subsets]
        return [(self._key(camera, c), c) for c in pts]

    def prefetch(
        self, recognizer, requests: Sequence[tuple], min_leds: int, max_drop: int = 3
    ) -> None:
        """Send the whole clusters (≥ ``min_leds`` blobs) of the first blob set of ``requests``
        (``(camera, px)`` pairs) through the network, with those of the other blob sets that
        ride along for free — the ones of a size already in the call (the network runs one pass
        per cluster size); decoded later only if :meth:`readings` asks.  ``max_drop``: the
        cluster split of :meth:`~navigation.neural.recognizer.NeuralRecognizer.clusters`."""
        reqs, sizes = [], set()
        for k, (camera, px) in enumerate(requests):
            groups = self.clusters(recognizer, camera, px, None, max_drop)
            take = [c for c in groups if len(c) >= min_leds and (k == 0 or len(c) in sizes)]
            if k == 0:
                sizes = {len(c) for c in take}
            reqs.append((camera, self._items(camera, px, take)))
        self._evaluate(recognizer, reqs)

    def readings(
        self, recognizer, camera, px: Array, subsets: Sequence[Array], min_prob: float
    ) -> list[list]:
        """Per blob subset (indices into ``px``) its marker readings of probability ≥
        ``min_prob`` (:meth:`~navigation.neural.recognizer.NeuralRecognizer.alternatives` of
        its :meth:`~navigation.neural.recognizer.NeuralRecognizer.classify` answer, indices
        into the subset; ``[]`` for unknown).  The subsets not seen before are sent through the
        network in one call."""
        items = self._items(camera, px, subsets)
        self._evaluate(recognizer, [(camera, items)])
        out = []
        for k, _ in items:
            kp = (k, min_prob)
            if kp not in self._readings:
                arrays, R_cam_view, i, n = self._rows[k]
                if 1.0 - arrays.class_prob[i, -1] < recognizer.min_marker_prob:
                    self._readings[kp] = []  # unknown: no marker reading (as classify)
                else:
                    cand = recognizer.candidate(arrays, R_cam_view, i, n)
                    alts = recognizer.alternatives(cand, min_prob) if cand.is_marker else []
                    self._readings[kp] = alts
            out.append(self._readings[kp])
        return out
