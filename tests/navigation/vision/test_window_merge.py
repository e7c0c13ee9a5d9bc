"""The windows' merge (only where the box saves pixels) and the spots seen twice kept once."""

import numpy as np
import pytest

from navigation.tracking import window_kernels
from navigation.vision import kernels
from navigation.vision.blob_config import Blobs
from navigation.vision.window_merge import merge_windows, merge_windows_unchecked, unique_spots
from planning.errors import InputError, ShapeError


def test_disjoint_windows_stay_apart():
    wins = [(0, 0, 10, 10), (12, 0, 20, 10), (100, 100, 110, 110)]
    assert merge_windows(wins) == wins


def test_overlapping_windows_merge_only_when_the_box_saves_pixels():
    # 100 + 100 px, box 15×10 = 150: merged
    assert merge_windows([(0, 0, 10, 10), (5, 0, 15, 10)]) == [(0, 0, 15, 10)]
    # diagonal overlap of 5×5: box 15×15 = 225 > 200, kept apart
    diag = [(0, 0, 10, 10), (5, 5, 15, 15)]
    assert merge_windows(diag) == diag
    # exactly equal: 200 + 200 = box 20×20 = 400 (no more pixels): merged
    assert merge_windows([(0, 0, 20, 10), (0, 0, 10, 20)]) == [(0, 0, 20, 20)]


def test_nested_and_touching_windows():
    assert merge_windows([(0, 0, 50, 50), (10, 10, 20, 20)]) == [(0, 0, 50, 50)]
    assert merge_windows([(10, 10, 20, 20), (0, 0, 50, 50)]) == [(0, 0, 50, 50)]
    # sharing an edge over the same rows: the box is their union
    assert merge_windows([(0, 0, 10, 10), (10, 0, 30, 10)]) == [(0, 0, 30, 10)]
    # touching at a corner only: apart
    corner = [(0, 0, 10, 10), (10, 10, 20, 20)]
    assert merge_windows(corner) == corner
    # a merged box can absorb a third (the scan restarts after each merge)
    got = merge_windows([(0, 0, 10, 10), (40, 0, 50, 10), (10, 0, 40, 10)])
    assert got == [(0, 0, 50, 10)]


def test_bad_windows_raise():
    with pytest.raises(ShapeError, match=r"rects\[1\].*integers"):
        merge_windows([(0, 0, 1, 1), (0, 0, 1)])
    with pytest.raises(ShapeError, match=r"rects\[0\].*integers"):
        merge_windows([(0.0, 0, 1, 1)])
    with pytest.raises(InputError, match=r"rects\[0\].*x0 < x1 and y0 < y1"):
        merge_windows([(5, 0, 5, 3)])
    with pytest.raises(InputError, match=r"rects\[1\].*x0 < x1 and y0 < y1"):
        merge_windows([(0, 0, 1, 1), (0, 4, 2, 3)])


@pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba not installed")
def test_the_compiled_merge_is_the_python_one():
    rng = np.random.default_rng(3)
    n_merged = 0
    for _ in range(300):
        n = int(rng.integers(1, 13))
        lo = rng.integers(0, 500, size=(n, 2))
        r = np.c_[lo, lo + rng.integers(1, 120, size=(n, 2))].astype(np.int64)
        want = merge_windows_unchecked([tuple(int(v) for v in w) for w in r])
        m = window_kernels._merge(r, n)
        assert [tuple(int(v) for v in w) for w in r[:m]] == want
        n_merged += n - m
    assert n_merged > 50  # the random windows do merge, and in the same order


def _blobs(cen: list[list[float]], areas: list[int]) -> Blobs:
    k = len(areas)
    return Blobs(np.array(cen, float).reshape(k, 2), np.array(areas), np.full(k, 200, np.uint8),
                 np.arange(k, dtype=float), np.ones(k))  # fmt: skip


def test_unique_spots_keeps_a_spot_seen_twice_once():
    b = _blobs([[5.25, 7.5], [30.0, 1.0], [5.25, 7.5], [5.25, 7.6]], [9, 4, 9, 9])
    got = unique_spots(b)
    np.testing.assert_array_equal(got.centroids, [[5.25, 7.5], [30.0, 1.0], [5.25, 7.6]])
    np.testing.assert_array_equal(got.flux, [0.0, 1.0, 3.0])  # the first of the two kept
    # same place, other area: two spots
    assert unique_spots(_blobs([[1.0, 1.0], [1.0, 1.0]], [3, 4])).count == 2
    assert unique_spots(_blobs([[1.0, 1.0]], [3])).count == 1
