"""Congruence of LED point sets: the exact subset search of the marker design checker.

:mod:`navigation.markers.design` asks whether the visible LEDs of a view could be another
design (or the same design in another pose).  That is a rigid fit of ``m`` points onto
*any* ``m`` LEDs of a design, in any order: :func:`best_match` answers it exactly up to
``safe_rms_m``.  Injective LED maps are grown LED by LED and pruned as soon as one segment
length differs by more than ``√(2m)·safe_rms_m`` (:func:`congruent_maps`; for such a map
the RMS over ``m`` LEDs exceeds ``safe_rms_m``), then fitted in batches of SVDs (Arun /
Umeyama, :func:`navigation.markers.batch_fit.batch_rigid_fit`).  Also here: a design's
self-congruences (:func:`self_symmetries`: the mirror axis of the T and the Seven) and the
closest segment-length signature of two designs (:func:`signature_gap`).  Lengths in
metres.
"""

from __future__ import annotations

import itertools

import numpy as np

from navigation.markers.batch_fit import batch_rigid_fit
from navigation.markers.design_types import DesignCheckConfig
from navigation.markers.geometry import MarkerGeometry
from planning.se3 import Array

INF = float("inf")


def congruent_maps(src: Array, dst: Array, bound: float) -> Array:
    """All injective maps src → dst (as (M, m) index arrays) whose segment lengths all
    agree within ``bound`` [m]."""
    ds = np.linalg.norm(src[:, None] - src[None], axis=2)
    dd = np.linalg.norm(dst[:, None] - dst[None], axis=2)
    m, n = len(src), len(dst)
    maps = np.arange(n)[:, None]
    for level in range(1, m):
        new = np.arange(n)
        cand = np.repeat(maps, n, axis=0)
        nxt = np.tile(new, len(maps))
        ok = ~np.any(cand == nxt[:, None], axis=1)
        err = np.abs(dd[cand, nxt[:, None]] - ds[:level, level][None, :])
        ok &= np.all(err <= bound, axis=1)
        maps = np.column_stack([cand[ok], nxt[ok]])
        if len(maps) == 0:
            break
    return maps


def best_match(
    src: Array,
    src_normal: Array | None,
    dst: Array,
    dst_normal: Array | None,
    config: DesignCheckConfig,
    exclude: tuple[int, ...] | None = None,
) -> tuple[float, float, tuple[int, ...]]:
    """Best rigid fit of the points ``src`` (m, 3) onto any m LEDs of ``dst`` (n, 3).

    Returns ``(rms, rms_any, mapping)``: the best RMS [m] among fits whose ``dst``
    normal lands within ``max_normal_angle_deg`` of ``src_normal`` (facing), the best
    RMS ignoring facing, and the facing-respecting mapping.  ``exclude`` removes one
    mapping (the identity of a view onto its own design).  ``inf`` = no fit under
    ``safe_rms_m``.
    """
    m = len(src)
    if m > len(dst):
        return INF, INF, ()
    bound = np.sqrt(2.0 * m) * config.safe_rms_m
    maps = congruent_maps(src, dst, bound)
    if exclude is not None and len(maps):
        maps = maps[~np.all(maps == np.asarray(exclude)[None, :], axis=1)]
    if len(maps) == 0:
        return INF, INF, ()
    out_rms, out_any, out_map = INF, INF, ()
    for chunk in range(0, len(maps), 4096):
        mp = maps[chunk : chunk + 4096]
        fit = batch_rigid_fit(dst[mp], np.repeat(src[None], len(mp), axis=0))
        rms = fit.rms
        if len(rms) and rms.min() < out_any:
            out_any = float(rms.min())
        facing = np.ones(len(mp), dtype=bool)
        if src_normal is not None and dst_normal is not None:
            n_in_src = fit.R @ dst_normal
            cos = n_in_src @ src_normal
            facing = cos > np.cos(np.radians(config.max_normal_angle_deg))
        if facing.any():
            k = int(np.argmin(np.where(facing, rms, INF)))
            if rms[k] < out_rms:
                out_rms, out_map = float(rms[k]), tuple(int(i) for i in mp[k])
    cap = config.safe_rms_m
    return (
        out_rms if out_rms < cap else INF,
        out_any if out_any < cap else INF,
        out_map if out_rms < cap else (),
    )


def self_symmetries(m: MarkerGeometry) -> tuple[int, int]:
    """(mirror poses, unresolved poses): non-identity self-congruences of ``m`` (LED
    permutations fitting ``m`` onto itself within 0.1 µm RMS).  Mirror poses flip the
    normal (told apart by LED facing); unresolved ones keep it, or ``m`` has no normal."""
    n = m.n_leds
    perms = np.array(list(itertools.permutations(range(n)))[1:], dtype=np.intp)
    if n > 7:  # 8! maps: use the pruned search instead
        perms = congruent_maps(m.leds, m.leds, 1e-6)
        perms = perms[~np.all(perms == np.arange(n)[None], axis=1)]
    if len(perms) == 0:
        return 0, 0
    fit = batch_rigid_fit(m.leds[perms], np.repeat(m.leds[None], len(perms), axis=0))
    sym = fit.rms < 1e-7
    if not sym.any():
        return 0, 0
    if m.normal is None:
        return 0, int(sym.sum())
    cos = (fit.R[sym] @ m.normal) @ m.normal
    return int(np.sum(cos < 0)), int(np.sum(cos >= 0))


def signature_gap(a: MarkerGeometry, b: MarkerGeometry) -> float:
    """Closest segment-length signature match [m]: the largest difference between the
    sorted segment lengths of the smaller design and those of the best same-size LED
    subset of the other."""
    small, large = (a, b) if a.n_leds <= b.n_leds else (b, a)
    sa = small.segments()
    best = INF
    for subset in itertools.combinations(range(large.n_leds), small.n_leds):
        sub = large.leds[list(subset)]
        d = np.linalg.norm(sub[:, None] - sub[None], axis=2)
        sb = np.sort(d[np.triu_indices(len(sub), 1)])
        best = min(best, float(np.max(np.abs(sa - sb))))
    return best


__all__ = ["INF", "best_match", "congruent_maps", "self_symmetries", "signature_gap"]
