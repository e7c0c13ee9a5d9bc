"""Exact congruence search of the design checker (navigation.markers.congruence)."""

import numpy as np
import pytest

from navigation.markers.congruence import (
    INF,
    best_match,
    congruent_maps,
    self_symmetries,
    signature_gap,
)
from navigation.markers.design import DesignCheckConfig
from navigation.markers.geometry import MarkerGeometry, default_marker

Z = np.array([0.0, 0.0, 1.0])


def _marker(name, pts_mm, normal=Z):
    p = np.c_[np.asarray(pts_mm, float), np.zeros(len(pts_mm))] / 1000.0
    return MarkerGeometry(name, p - p.mean(axis=0), normal)


SQUARE = [(0, 0), (20, 0), (20, 20), (0, 20)]
RING8 = [(0, 0), (20, 0), (40, 0), (40, 20), (40, 40), (20, 40), (0, 40), (0, 20)]


def test_congruent_maps_of_a_scalene_triangle():
    tri = _marker("tri", [(0, 0), (30, 0), (0, 17)]).leds
    np.testing.assert_array_equal(congruent_maps(tri, tri, 1e-6), [[0, 1, 2]])
    sq = _marker("sq", SQUARE).leds
    assert len(congruent_maps(sq, sq, 1e-6)) == 8  # the dihedral group of the square


@pytest.mark.parametrize("pts", [SQUARE, RING8])  # 4 LEDs: all permutations; 8: pruned
def test_self_symmetries_of_a_square(pts):
    """Reflections flip the normal (mirror poses, resolved by facing); the three
    rotations keep it (never resolvable); without a normal all seven are unresolved."""
    assert self_symmetries(_marker("sq", pts)) == (4, 3)
    assert self_symmetries(_marker("sq", pts, None)) == (0, 7)
    assert self_symmetries(_marker("tri", [(0, 0), (30, 0), (0, 17)])) == (0, 0)


def test_signature_gap():
    five = _marker("five", [(0, 0), (30, 0), (0, 17), (25, 40), (50, 10)])
    four = MarkerGeometry("four", five.leds[:4], Z)
    assert signature_gap(five, five) == pytest.approx(0.0, abs=1e-12)
    assert signature_gap(four, five) == pytest.approx(0.0, abs=1e-12)
    assert signature_gap(_marker("sq", SQUARE), five) > 1e-3


def test_best_match_respects_facing_and_exclude():
    cfg = DesignCheckConfig()
    L = default_marker("L")
    rms, rms_any, mapping = best_match(L.leds, L.normal, L.leds, L.normal, cfg)
    assert rms < 1e-9 and mapping == (0, 1, 2, 3, 4)
    # the L is chiral: its only other fit is the mirrored (facing-away) one, if any
    rms, rms_any, _ = best_match(L.leds, L.normal, L.leds, L.normal, cfg, (0, 1, 2, 3, 4))
    assert rms == INF
    mirrored = L.leds * [-1, 1, 1]
    rms, rms_any, _ = best_match(mirrored, L.normal, L.leds, L.normal, cfg)
    assert rms == INF and rms_any < 1e-9  # congruent only by turning it over
