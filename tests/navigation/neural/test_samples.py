"""Sample batches: the marker table pads the LED sets; batches join and subset field-wise."""

import numpy as np
import pytest

from navigation.markers.geometry import default_markers
from navigation.neural.dataset import marker_samples, stray_samples
from navigation.neural.samples import Samples, concatenate, marker_table
from navigation.vision.camera import bumblebee2
from planning.errors import InputError


def test_marker_table_pads_the_led_sets():
    markers = default_markers()
    table = marker_table(markers)
    counts = [len(m.leds) for m in markers]
    assert table.valid.sum(1).tolist() == counts
    assert table.offsets.tolist() == np.concatenate([[0], np.cumsum(counts)[:-1]]).tolist()
    assert table.n_slots == sum(counts)
    assert np.allclose(np.linalg.norm(table.normals, axis=1), 1.0)


def test_marker_table_needs_a_marker():
    with pytest.raises(InputError, match="markers"):
        marker_table([])


def test_concatenate_and_subset():
    cam, markers = bumblebee2().left, default_markers()
    a = marker_samples(markers, cam, np.random.default_rng(0), 20)
    b = stray_samples(markers, cam, np.random.default_rng(1), 5)
    ab = concatenate([a, b])
    assert isinstance(ab, Samples) and len(ab) == len(a) + len(b)
    tail = ab.subset(np.arange(len(a), len(ab)))
    assert all(np.array_equal(x, y) for x, y in zip(tail, b))
