"""Fit and verification of hypotheses (navigation.markers.identify.verify, pure functions of
the marker tables): gates, LED facing, the one-outlier retry, re-association."""

import numpy as np

from navigation.markers.geometry import default_markers
from navigation.markers.identify.tables import marker_tables
from navigation.markers.identify.verify import fit_hypotheses, gate, verify, verify_full
from planning import se3
from tests.navigation.markers.identify.test_identifier import CONFIG

FACE = se3.make_transform(np.diag([1.0, -1.0, -1.0]), (0.01, 0.02, 0.5))  # z toward the camera
AWAY = se3.make_transform(np.eye(3), (0.01, 0.02, 0.5))
MARKERS = default_markers()
MT = marker_tables(MARKERS)
J_T = MT.names.index("T")


def _frame(T_cam_marker, shift=None):
    P = se3.apply(T_cam_marker, MARKERS[J_T].leds)
    if shift is not None:
        P[shift] += [4e-3, 0.0, 0.0]  # one LED 4 mm off (e.g. a merged stray reflection)
    _, var_ray, var_lat = CONFIG.noise.sigmas(P)
    return P, var_ray + 2.0 * var_lat


def _verify(P, s2, corr, retry=True, reassociate=False, anchor=None, NB=None):
    hj = np.array([J_T])
    corr = np.array([corr], dtype=np.intp)
    return verify(
        MT, CONFIG, P, s2, hj, corr, NB=NB, anchor=anchor, reassociate=reassociate, retry=retry
    )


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


def test_full_fit_shortcut_agrees_with_fit_and_gate():
    """verify_full (the cluster shortcut's) gives the fit and gates of fit_hypotheses +
    gate on hypotheses that use every LED."""
    for T, shift in ((FACE, None), (AWAY, None), (FACE, 3)):
        P, s2 = _frame(T, shift)
        hj = np.array([J_T])
        corr = np.array([[0, 1, 2, 3, 4]], dtype=np.intp)
        a = verify_full(MT, CONFIG, P, s2, hj, corr)
        b = gate(MT, CONFIG, P, hj, corr, fit_hypotheses(MT, P, s2, hj, corr))
        assert a.ok[0] == b.ok[0] and a.count[0] == b.count[0] == 5
        np.testing.assert_allclose(a.R, b.R, atol=1e-12)
        np.testing.assert_allclose(a.t, b.t, atol=1e-12)
        np.testing.assert_allclose(a.score, b.score, atol=1e-9)
