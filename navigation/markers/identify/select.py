"""Global exclusive choice among verified marker hypotheses (step 5 of
:mod:`navigation.markers.identify.identifier`, paper III.B.2).

Hypotheses that passed the gates compete for points and markers: **one hypothesis per
marker, one marker per point**.  The selection that explains the most LEDs wins (each
hypothesis scores ``LEDs − rms_weight·nrms/max_nrms``, plus ``prior_bonus`` when it agrees
with its marker's prior); a marker whose interpretation differs between selections within
``tie_margin`` of the best is **ambiguous** — never guessed (:func:`select`).  Two
interpretations count as the same when they give the same pose (within 2° and 2 mm,
:func:`same_pose`: twin LEDs of a symmetric pattern swapped).

Before the full search, :func:`claim_uncontested` takes the passing full fits of stage A
that no other interpretation contests; :func:`select_exclusive` runs the search on the
rest.  Points are sets of indices, held as Python int bit masks (:func:`point_mask`).
"""

from __future__ import annotations

import numpy as np

from navigation.markers.identify.config import Chosen, Claims, Verified
from planning.se3 import Array


def point_mask(row: Array) -> int:
    """Bit mask of the point indices ≥ 0 in ``row`` (a correspondence, −1 = unused)."""
    m = 0
    for p in row.tolist():
        if p >= 0:
            m |= 1 << p
    return m


def same_pose(R1: Array, t1: Array, R2: Array, t2: Array) -> bool:
    """Whether two poses agree within 2° of rotation and 2 mm of translation [m]."""
    cos = (np.trace(R1.T @ R2) - 1.0) / 2.0
    return bool(cos > np.cos(np.radians(2.0)) and np.linalg.norm(t1 - t2) < 2e-3)


def select(
    hj: list[int],
    masks: list[int],
    score: list[float],
    poses: list[tuple[Array, Array]],
    margin: float,
    max_nodes: int,
) -> dict[int, int]:
    """Choose non-conflicting hypotheses (one per marker, no shared point).

    ``hj``: marker of each hypothesis; ``masks``: its points (:func:`point_mask`);
    ``score``: its score; ``poses``: its (R, t) [m].  Returns marker → hypothesis index,
    or −1 for ambiguous; markers not in the dict are missing.  Maximises the total score
    (depth-first over markers with an upper bound, at most ``max_nodes`` nodes); markers
    whose choice differs between selections within ``margin`` of the best are ambiguous,
    unless the differing choices give the same pose (:func:`same_pose`).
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
                and (p == first or same_pose(*poses[p], *poses[first]))
            )
            for p in picks
        )
        if not same:
            out[j] = -1
        elif first is not None:
            out[j] = max((p for p in picks if p is not None), key=lambda h: score[h])
    return out


def claim_uncontested(v: Verified, hj: Array, corr: Array, count0: Array, K: int) -> Claims:
    """Claim each passing full fit of ``v`` that nothing contests (stage A).

    A passing fit is contested by another passing fit sharing a point or its marker, or
    by a rival: any hypothesis of another marker that shares a point and matched at
    least as many LEDs.

    Args:
        v: the verified full fits.
        hj: (H,) marker of every hypothesis before verification.
        corr: (H, n_max) their correspondences (point or −1).
        count0: (H,) their matched LEDs.
        K: number of points.

    Returns:
        The uncontested fits and their points ((K+1,) bools, sentinel K).
    """
    chosen: Chosen = {}
    claimed = np.zeros(K + 1, dtype=bool)
    passing = v.ok.nonzero()[0]
    if len(passing) == 0:
        return Claims(chosen, claimed)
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
    return Claims(chosen, claimed)


def select_exclusive(v: Verified, claimed: Array, margin: float, max_nodes: int) -> Chosen:
    """Global choice (:func:`select`) among the passing hypotheses of ``v`` that use no
    ``claimed`` point, one per distinct (marker, correspondence).

    Args:
        v: the verified hypotheses.
        claimed: (K+1,) bools, points already taken.
        margin: selections within this score of the best make a marker ambiguous.
        max_nodes: cap on the search.

    Returns:
        marker → (``v``, row), or None for an ambiguous marker.
    """
    chosen: Chosen = {}
    passing = [int(p) for p in v.ok.nonzero()[0] if not claimed[v.corr[p]].any()]
    seen: set[tuple[int, ...]] = set()
    uniq: list[int] = []
    for p in passing:  # unique (marker, correspondence) after re-association
        key = (int(v.hj[p]), *v.corr[p].tolist())
        if key not in seen:
            seen.add(key)
            uniq.append(p)
    if uniq:
        picks = select(
            [int(v.hj[p]) for p in uniq],
            [point_mask(v.corr[p]) for p in uniq],
            [float(v.score[p]) for p in uniq],
            [(v.R[p], v.t[p]) for p in uniq],
            margin,
            max_nodes,
        )
        for j, c in picks.items():
            chosen[j] = None if c == -1 else (v, uniq[c])
    return chosen


__all__ = [
    "claim_uncontested",
    "point_mask",
    "same_pose",
    "select",
    "select_exclusive",
]
