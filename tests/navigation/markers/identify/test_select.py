"""Global exclusive choice (navigation.markers.identify.select): one hypothesis per marker, one
marker per point, ambiguity within the tie margin, uncontested claims."""

import numpy as np

from navigation.markers.identify.config import Verified
from navigation.markers.identify.select import (
    claim_uncontested,
    point_mask,
    same_pose,
    select,
    select_exclusive,
)

I3, Z3 = np.eye(3), np.zeros(3)
MARGIN, NODES = 0.25, 20000


def _rz(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _hyp(points):
    return point_mask(np.array(points))


def test_point_mask_and_same_pose():
    assert point_mask(np.array([0, 3, -1, 5])) == 0b101001
    assert point_mask(np.array([-1, -1])) == 0
    assert same_pose(I3, Z3, _rz(1.5), np.array([1.5e-3, 0, 0]))
    assert not same_pose(I3, Z3, _rz(3.0), Z3)
    assert not same_pose(I3, Z3, I3, np.array([0, 2.5e-3, 0]))


def test_fast_path_takes_each_markers_clear_best():
    hj = [0, 1, 1]
    masks = [_hyp([0, 1, 2, 3]), _hyp([4, 5, 6, 7]), _hyp([8, 9, 10, 11])]
    score = [4.0, 3.9, 3.0]  # marker 1: 3.9 beats 3.0 by more than the margin
    poses = [(I3, Z3)] * 3
    assert select(hj, masks, score, poses, MARGIN, NODES) == {0: 0, 1: 1}


def test_exclusivity_beats_greedy():
    """Marker 1's best hypothesis shares a point with marker 0's: the best *selection*
    gives marker 1 its second hypothesis (a per-marker greedy choice would lose marker 0
    or reuse point 3)."""
    hj = [0, 1, 1]
    masks = [_hyp([0, 1, 2, 3]), _hyp([3, 4, 5, 6]), _hyp([4, 5, 6, 7])]
    score = [4.0, 3.9, 3.5]
    poses = [(I3, Z3), (I3, np.array([0.05, 0, 0])), (I3, np.array([0.06, 0, 0]))]
    assert select(hj, masks, score, poses, MARGIN, NODES) == {0: 0, 1: 2}


def test_two_markers_on_the_same_points_within_the_margin_are_ambiguous():
    hj = [0, 1]
    masks = [_hyp([0, 1, 2, 3])] * 2
    poses = [(I3, Z3), (_rz(40.0), Z3)]
    assert select(hj, masks, [4.0, 3.9], poses, MARGIN, NODES) == {0: -1, 1: -1}
    # beyond the margin the better one wins and the other is missing
    assert select(hj, masks, [4.0, 3.5], poses, MARGIN, NODES) == {0: 0}


def test_rival_interpretations_of_one_marker():
    """Two near-equal hypotheses of one marker: ambiguous if their poses differ, the
    better one if they give the same pose (twin LEDs of a symmetric pattern swapped)."""
    hj = [0, 0]
    masks = [_hyp([0, 1, 2, 3]), _hyp([0, 1, 2, 4])]
    score = [3.95, 4.0]
    differ = [(I3, Z3), (_rz(30.0), Z3)]
    same = [(I3, Z3), (_rz(0.5), np.array([1e-4, 0, 0]))]
    assert select(hj, masks, score, differ, MARGIN, NODES) == {0: -1}
    assert select(hj, masks, score, same, MARGIN, NODES) == {0: 1}


def _verified(hj, corr, score, ok, count=None, t=None):
    hj = np.asarray(hj, dtype=np.intp)
    corr = np.asarray(corr, dtype=np.intp)
    H = len(hj)
    count = (corr >= 0).sum(axis=1) if count is None else np.asarray(count)
    t = np.zeros((H, 3)) if t is None else np.asarray(t, dtype=float)
    R = np.tile(np.eye(3), (H, 1, 1))
    return Verified(hj, corr, R, t, np.zeros(H), count, np.asarray(score), np.asarray(ok))


def test_claim_uncontested():
    K = 10
    v = _verified([0, 1], [[0, 1, 2, 3], [4, 5, 6, 7]], [4.0, 4.0], [True, True])
    # all hypotheses before verification: the two fits and a 3-LED one of marker 2 on
    # marker 1's points (fewer LEDs: not a rival)
    hj = np.array([0, 1, 2])
    corr = np.array([[0, 1, 2, 3], [4, 5, 6, 7], [6, 7, 8, -1]])
    chosen, claimed = claim_uncontested(v, hj, corr, (corr >= 0).sum(axis=1), K)
    assert set(chosen) == {0, 1} and chosen[1] == (v, 1)
    assert claimed[:8].all() and not claimed[8:].any()
    # a 4-LED hypothesis of marker 2 sharing point 5 contests marker 1
    hj = np.array([0, 1, 2])
    corr = np.array([[0, 1, 2, 3], [4, 5, 6, 7], [7, 8, 9, 5]])
    chosen, claimed = claim_uncontested(v, hj, corr, (corr >= 0).sum(axis=1), K)
    assert set(chosen) == {0}
    assert claimed[:4].all() and not claimed[4:].any()
    # two passing fits of the same marker contest each other
    v2 = _verified([0, 0], [[0, 1, 2, 3], [0, 1, 2, 4]], [4.0, 4.0], [True, True])
    chosen, claimed = claim_uncontested(v2, v2.hj, v2.corr, v2.count, K)
    assert chosen == {} and not claimed.any()


def test_select_exclusive_ignores_claimed_points_and_failures():
    K = 8
    v = _verified(
        [0, 1, 1],
        [[0, 1, 2, 3], [3, 4, 5, 6], [3, 4, 5, 7]],
        [4.0, 3.9, 3.95],
        [True, True, False],  # the last failed its gates
        t=[[0, 0, 0.5], [0.05, 0, 0.5], [0.05, 0, 0.5]],
    )
    chosen = select_exclusive(v, np.zeros(K + 1, dtype=bool), MARGIN, NODES)
    assert chosen == {0: None, 1: None}  # both explain point 3 about equally well
    claimed = np.zeros(K + 1, dtype=bool)
    claimed[6] = True  # point 6 belongs to a marker found before
    chosen = select_exclusive(v, claimed, MARGIN, NODES)
    assert chosen == {0: (v, 0)}
