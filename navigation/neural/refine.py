"""The exact geometric refinement of the network's LED labels on triangulated points.

Used by the stereo identification (:mod:`navigation.neural.identify`): the network says which
marker and, per blob, which LED; on the triangulated points every one-to-one LED assignment is
scored by its SVD fit (Arun et al. 1987; Umeyama 1991, :func:`navigation.markers.batch_fit.
batch_rigid_fit`) and the best usable one wins.  Only the assignments that can win are fitted
(a distance bound, see :func:`refine_labels`), which makes the usual case one small fit.
"""

from __future__ import annotations

from functools import lru_cache
from itertools import permutations

import numpy as np

from navigation.markers.batch_fit import batch_rigid_fit
from planning.se3 import Array

#: Most LED assignments :func:`refine_labels` scores in one batch.
MAX_ASSIGNMENTS = 5040


@lru_cache(maxsize=64)
def _assignments(n: int, k: int) -> tuple[Array, Array, Array]:
    """All ordered choices of k of n LEDs (count, k) and the index pairs i < j of k points."""
    perms = np.array(list(permutations(range(n), k)), dtype=int).reshape(-1, k)
    i, j = np.triu_indices(k, 1)
    for a in (perms, i, j):
        a.flags.writeable = False
    return perms, i, j


_PAIR_DISTANCES: dict[tuple, Array] = {}


def _assignment_distances(model: Array, k: int) -> Array:
    """LED–LED distances [m] (count, k(k−1)/2) of every assignment of :func:`_assignments`,
    memoised per LED geometry (a handful of markers)."""
    key = (model.tobytes(), model.shape, k)
    d = _PAIR_DISTANCES.get(key)
    if d is None:
        perms, i, j = _assignments(len(model), k)
        dm = np.sqrt(((model[:, None] - model[None]) ** 2).sum(-1))
        d = dm[perms[:, i], perms[:, j]]
        d.flags.writeable = False
        if len(_PAIR_DISTANCES) > 256:
            _PAIR_DISTANCES.clear()
        _PAIR_DISTANCES[key] = d
    return d


def refine_labels(model: Array, pts: Array, leds: Array, normal=None) -> Array:
    """The exact geometric refinement of the network's LED labels on triangulated points.

    Every one-to-one assignment of the k points (k, 3) to the marker's LEDs ``model`` (n, 3) is
    fitted by SVD (:func:`navigation.markers.batch_fit.batch_rigid_fit`) and the one with the lowest
    RMS — among non-collinear fits whose LEDs face the camera — replaces ``leds``.  A strongly
    tilted 4-LED view can be read with two LEDs swapped by the network (three collinear LEDs
    plus one are affine images of each other); in 3-D only one fits.  Skipped (the network's
    labels kept) when there are more than ``MAX_ASSIGNMENTS`` assignments.

    Only the assignments that can win are fitted: for any rigid motion the residuals ``r``
    bound the distance mismatch of every point pair, ``| |p_i − p_j| − |m_i − m_j| | ≤ |r_i| +
    |r_j| ≤ √(2k) RMS``, so an assignment whose largest mismatch exceeds ``√(2k)`` × the best
    RMS found cannot be the minimum (nor tie it).  The closest assignments by that bound are
    fitted first, then any other the bound does not exclude — the same choice as fitting all.
    """
    return refine(model, pts, leds, normal)[0]


def refine(model: Array, pts: Array, leds: Array, normal=None) -> tuple[Array, Array | None, float]:
    """:func:`refine_labels`, the SVD pose (4 × 4) of the chosen labels and its RMS [m]
    (``None``, NaN when the labels were kept without a fit)."""
    n, k = len(model), len(leds)
    count = int(np.prod(np.arange(n - k + 1, n + 1)))
    if k < 3 or count > MAX_ASSIGNMENTS:
        return leds, None, float("nan")
    perms, i, j = _assignments(n, k)
    if len(perms) == 0:  # more points than LEDs
        return leds, None, float("nan")
    dp = np.sqrt(((pts[i] - pts[j]) ** 2).sum(-1))
    lower = np.abs(_assignment_distances(model, k) - dp).max(1) / np.sqrt(2.0 * k)  # ≤ RMS [m]
    if not np.isfinite(lower).all():
        lower = np.zeros(len(perms))  # no bound: fit every assignment
    rms = np.full(len(perms), np.inf)
    ok = np.zeros(len(perms), dtype=bool)
    fitted = np.zeros(len(perms), dtype=bool)
    Rs, ts = np.zeros((len(perms), 3, 3)), np.zeros((len(perms), 3))
    todo = lower <= 2.0 * lower.min() + 0.5e-3
    if normal is not None:
        normal = np.asarray(normal, dtype=np.float64)
        dist = np.sqrt((pts * pts).sum(1))  # = np.linalg.norm(pts, axis=1)
    while todo.any():
        idx = np.flatnonzero(todo)
        fit = batch_rigid_fit(model[perms[idx]], np.broadcast_to(pts, (len(idx), k, 3)))
        good = fit.sv[:, 1] > 1e-2 * fit.sv[:, 0]
        if normal is not None:
            n_cam = fit.R @ normal
            good &= (-(pts @ n_cam.T).T / dist > 0.0).all(axis=1)
        rms[idx], ok[idx], fitted[idx], Rs[idx], ts[idx] = fit.rms, good, True, fit.R, fit.t
        best_rms = rms[ok].min() if ok.any() else np.inf
        if not np.isfinite(best_rms):
            best_rms = np.inf  # no usable fit yet (or a NaN): fit everything
        todo = ~fitted & (lower <= best_rms * (1.0 + 1e-9) + 1e-15)
    if not ok.any():
        return leds, None, float("nan")
    best = int(np.argmin(np.where(ok, rms, np.inf)))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rs[best], ts[best]
    return perms[best].copy(), T, float(rms[best])


def collinear(pb: Array, max_condition: float = 1e6) -> bool:
    """True when :func:`navigation.markers.rigid.rigid_fit` would refuse ``pb`` as its ``b`` points
    (condition of the centred points above ``max_condition``; the same arithmetic)."""
    if len(pb) < 3:
        return True
    w = np.full(len(pb), 1.0 / len(pb))
    qb = pb - w @ pb
    sv = np.linalg.svd(qb * np.sqrt(w)[:, None], compute_uv=False)
    condition = float(sv[0] / sv[1]) if sv[1] > 0 else float("inf")
    return condition > max_condition
