"""Single-linkage clustering of one camera's blobs."""

import numpy as np
import pytest

from navigation.markers.geometry import default_markers
from navigation.neural.clusters import (
    cluster_blobs,
    default_gap_px,
    marker_gap,
    split_longest_edge,
)
from navigation.vision.camera import bumblebee2
from planning.errors import InputError


def test_marker_gap_of_the_defaults():
    # all LEDs: 20 mm chains; one hidden: a 40 mm gap (middle of a bar or of L's column)
    assert marker_gap(default_markers(), max_hidden=0) == pytest.approx(0.020)
    assert marker_gap(default_markers(), max_hidden=1) == pytest.approx(0.040)


def test_default_gap_px_scales_with_focal_length_and_distance():
    cam = bumblebee2().left
    g = default_gap_px(cam, default_markers(), near=0.3)
    assert g == pytest.approx(1.05 * cam.fx * 0.040 / 0.3)
    assert default_gap_px(cam, default_markers(), near=0.6) == pytest.approx(g / 2)
    with pytest.raises(InputError, match="near"):
        default_gap_px(cam, default_markers(), near=0.0)


def test_two_groups_and_a_lone_stray():
    rng = np.random.default_rng(0)
    a = rng.normal(scale=10.0, size=(5, 2)) + np.array([100.0, 100.0])
    b = rng.normal(scale=10.0, size=(4, 2)) + np.array([400.0, 300.0])
    lone = np.array([[600.0, 50.0]])
    px = np.concatenate([a, b, lone])
    out = cluster_blobs(px, gap_px=60.0)
    assert [c.tolist() for c in out] == [[0, 1, 2, 3, 4], [5, 6, 7, 8]]


def test_oversize_cluster_is_split_at_the_longest_edge():
    left = np.column_stack([np.arange(7) * 10.0, np.zeros(7)])
    right = np.column_stack([np.arange(7) * 10.0 + 100.0, np.zeros(7)])  # 40 px gap
    px = np.concatenate([left, right])
    (whole,) = cluster_blobs(px, gap_px=45.0, max_points=20)
    assert len(whole) == 14
    parts = cluster_blobs(px, gap_px=45.0, max_points=12)
    assert sorted(len(p) for p in parts) == [7, 7]
    halves = split_longest_edge(px, np.arange(14))
    assert sorted(h.tolist() for h in halves) == [list(range(7)), list(range(7, 14))]


def test_cluster_errors_and_small_input():
    assert cluster_blobs(np.zeros((2, 2)), 10.0) == []
    with pytest.raises(InputError, match="gap_px"):
        cluster_blobs(np.zeros((4, 2)), -1.0)
