"""Congruent views: the LED subsets no recognizer can tell apart."""

import numpy as np

from navigation.markers.geometry import MarkerGeometry, default_markers
from navigation.neural.congruence import congruent_partners, congruent_views
from navigation.neural.samples import marker_table


def test_congruent_views_of_the_defaults():
    markers = default_markers()
    views = congruent_views(markers)
    one_hidden = {(c, b) for c, b in views if bin(b).count("1") == 4}
    # T without LED 0 ≡ Seven without LED 4; T without 2 ≡ L without 0 ≡ Seven without 0
    full = 0b11111
    expected = {
        (0, full & ~1),
        (2, full & ~(1 << 4)),
        (0, full & ~(1 << 2)),
        (1, full & ~1),
        (2, full & ~1),
    }
    assert one_hidden == expected
    assert not any(bin(b).count("1") == 5 for _, b in views)  # full markers are distinct
    table = marker_table(markers)
    assert table.congruent.sum() == len(views)


def test_partners_name_the_other_markers():
    partners = congruent_partners(default_markers())
    full = 0b11111
    assert partners[(0, full & ~(1 << 2))] == {1, 2}  # T w/o 2 ≡ L w/o 0 ≡ Seven w/o 0
    assert partners[(0, full & ~1)] == {2}


def test_distinct_designs_have_no_congruent_views():
    """A marker and a scaled copy share no congruent view (all lengths differ)."""
    t = default_markers()[0]
    big = MarkerGeometry("T2", t.leds * 1.5, t.normal)
    assert congruent_views([t, big], max_hidden=1) == []
    assert np.all(~marker_table([t, big]).congruent)
