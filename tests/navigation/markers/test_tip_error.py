"""Predicted tool-tip error: West & Maurer's closed form, and what the lever arm does."""

import math

import numpy as np
import pytest

from navigation.markers.geometry import MarkerGeometry, default_marker
from navigation.markers.tip_error import tip_error, tre_at
from planning.errors import InputError


def _west_maurer(leds, d, sigma):
    """TRE² = (FLE²/N)(1 + ⅓ Σ_k d_k²/f_k²), FLE² = 3σ² (West & Maurer 2004, eq. 6)."""
    q = leds - leds.mean(axis=0)
    _, _, Vt = np.linalg.svd(q)
    s = 0.0
    for e in Vt:
        f2 = np.mean(np.sum(q * q, axis=1) - (q @ e) ** 2)
        d2 = d @ d - (d @ e) ** 2
        s += d2 / f2
    return math.sqrt(3 * sigma**2 / len(q) * (1 + s / 3))


@pytest.mark.parametrize("name", ["T", "L", "Seven"])
def test_matches_west_and_maurer(name):
    m = default_marker(name)
    q = m.leds - m.leds.mean(axis=0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        d = rng.normal(size=3) * 0.08
        assert tre_at(q, d, 0.2e-3) == pytest.approx(_west_maurer(m.leds, d, 0.2e-3), rel=1e-9)


def test_the_lever_arm_and_the_plane():
    m = default_marker("L")
    near, far = tip_error(m, 0.0, 0.1e-3), tip_error(m, 0.1, 0.1e-3)
    assert near.along_normal == pytest.approx(math.sqrt(3 / m.n_leds) * 0.1e-3, rel=1e-9)
    assert far.in_plane_worst > far.in_plane_best > near.along_normal
    # linear in the noise
    assert tip_error(m, 0.1, 0.2e-3).in_plane_worst == pytest.approx(2 * far.in_plane_worst)
    # a wider marker with the same LED count does better at the same lever arm
    wide = MarkerGeometry("W", m.leds * 2.0, m.normal)
    assert tip_error(wide, 0.1, 0.1e-3).in_plane_worst < far.in_plane_worst


def test_bad_inputs():
    with pytest.raises(InputError, match="offset"):
        tip_error(default_marker("T"), -1.0, 1e-4)
    with pytest.raises(InputError, match="sigma"):
        tip_error(default_marker("T"), 0.1, math.nan)
