"""Fit and verification of hypotheses (navigation.markers.identify.verify, through the
Identifier that mixes it in): gates, LED facing, the one-outlier retry, re-association."""

import numpy as np

from navigation.markers.geometry import default_markers
from navigation.markers.identify.identifier import Identifier
from planning import se3
from tests.navigation.markers.identify.test_identifier import CONFIG

FACE = se3.make_transform(np.diag([1.0, -1.0, -1.0]), (0.01, 0.02, 0.5))  # z toward the camera
AWAY = se3.make_transform(np.eye(3), (0.01, 0.02, 0.5))
IDENT = Identifier(default_markers(), CONFIG)
J_T = [m.name for m in IDENT.markers].index("T")


def _frame(T_cam_marker, shift=None):
    P = se3.apply(T_cam_marker, IDENT.markers[J_T].leds)
    if shift is not None:
        P[shift] += [4e-3, 0.0, 0.0]  # one LED 4 mm off (e.g. a merged stray reflection)
    _, var_ray, var_lat = CONFIG.noise.sigmas(P)
    return P, var_ray + 2.0 * var_lat


def _verify(P, s2, corr, retry=True, reassociate=False, anchor=None, NB=None):
    hj = np.array([J_T])
    corr = np.array([corr], dtype=np.intp)
    return IDENT._verify(P, s2, NB, hj, corr, anchor, reassociate, None, retry)


def test_exact_fit_passes_and_facing_away_fails():
    P, s2 = _frame(FACE)
    v = _verify(P, s2, [0, 1, 2, 3, 4])
    assert v.ok[0] and v.count[0] == 5 and v.rms[0] < 1e-9
    np.testing.assert_allclose(v.R[0], FACE[:3, :3], atol=1e-9)
    P, s2 = _frame(AWAY)
    assert not _verify(P, s2, [0, 1, 2, 3, 4]).ok[0]


def test_one_outlier_is_dropped_by_the_retry():
    P, s2 = _frame(FACE, shift=3)
    assert not _verify(P, s2, [0, 1, 2, 3, 4], retry=False).ok[0]
    v = _verify(P, s2, [0, 1, 2, 3, 4])
    assert v.ok[0] and v.count[0] == 4
    np.testing.assert_array_equal(v.corr[0], [0, 1, 2, -1, 4])


def test_too_few_leds_fail_the_gates():
    P, s2 = _frame(FACE)
    assert not _verify(P, s2, [0, 1, 2, -1, -1]).ok[0]  # 3 LEDs < min_leds = 4


def test_reassociation_recovers_a_missed_led():
    """A hypothesis that missed LED 4 gets it back from the neighbours after the fit."""
    P, s2 = _frame(FACE)
    NB = np.tile(np.arange(5), (5, 1))
    v = _verify(P, s2, [0, 1, 2, 3, -1], reassociate=True, anchor=np.array([0]), NB=NB)
    assert v.ok[0] and v.count[0] == 5
    np.testing.assert_array_equal(v.corr[0], [0, 1, 2, 3, 4])
