"""The maximum-likelihood ceiling of one-camera recognition (navigation.neural.ambiguity)."""

import numpy as np
import pytest

from navigation.markers.geometry import MarkerGeometry, default_markers
from navigation.neural.ambiguity import Confusion, hypotheses, ml_confusion
from navigation.vision.camera import bumblebee2
from planning.errors import InputError
from planning.se3 import from_rotvec


@pytest.fixture(scope="module")
def cam():
    return bumblebee2().left


def _view(cam, marker, leds, rotvec, distance=0.5, noise=0.0, seed=0):
    """Pixels of ``marker``'s LEDs ``leds`` at ``distance`` [m] on the optical axis, marker
    rotated by ``rotvec`` from facing the camera."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0]) @ from_rotvec(rotvec)[:3, :3]
    pts = np.asarray(marker.leds)[leds]
    T[:3, 3] = [0.0, 0.0, distance] - T[:3, :3] @ pts.mean(0)
    px = np.asarray(cam.project(pts @ T[:3, :3].T + T[:3, 3]))
    return px + np.random.default_rng(seed).normal(scale=noise, size=px.shape)


def test_hypotheses_count_every_ordered_subset():
    h = hypotheses(default_markers(), 4)
    assert len(h.marker) == 3 * 5 * 24  # 3 markers × C(5,4) subsets × 4! orders
    # the residual maker annihilates exact affine images of the LED layout
    k = 7
    uv = h.obj[k][:, :2] @ np.array([[1.3, 0.2], [-0.4, 0.8]]) + [0.1, -0.2]
    assert np.abs(h.residual_maker[k] @ uv).max() < 1e-12


def test_frontal_view_is_not_confused(cam):
    """Facing the camera, the T without its stem end cannot be any other marker's view."""
    m = default_markers()
    px = _view(cam, m[0], [0, 1, 2, 3], [0.0, 0.0, 0.3], noise=0.1)
    c = ml_confusion(cam, m, px, 0, [0, 1, 2, 3], 0.1)
    assert c.true_cost < 20.0
    assert not c.confused and c.alt_cost > 100.0 * max(c.true_cost, 1.0)


def test_affine_twins_are_confused_when_the_tilt_range_admits_them(cam):
    """The T without its stem end and the Seven without its first LED: three equally spaced
    collinear LEDs plus one — affine images of each other.  Seen at ~57° tilt the Seven's
    layout explains the T's exact view within 0.5 χ² (0.1 px); another view needs the Seven
    tilted beyond 60°, so the tilt range decides."""
    m = default_markers()
    T4 = MarkerGeometry("T4", np.asarray(m[0].leds)[[0, 1, 2, 3]], normal=(0.0, 0.0, 1.0))
    S4 = MarkerGeometry("S4", np.asarray(m[2].leds)[[1, 2, 3, 4]], normal=(0.0, 0.0, 1.0))
    leds = [0, 1, 2, 3]
    px = _view(cam, T4, leds, [0.7, 0.7, 0.0])
    c = ml_confusion(cam, [T4, S4], px, 0, leds, 0.1, max_tilt=np.radians(60.0))
    assert c.true_cost < 1e-6 and c.alt_cost < 0.5 and c.alt_marker == 1  # χ²₂ mean is 2
    noisy = [
        ml_confusion(
            cam, [T4, S4], _view(cam, T4, leds, [0.7, 0.7, 0.0], noise=0.1, seed=k), 0, leds, 0.1
        ).confused
        for k in range(40)
    ]
    assert 0.2 <= np.mean(noisy) <= 0.8  # a coin toss for any recognizer
    px = _view(cam, T4, leds, [0.0, 1.0, 0.3])
    wide = ml_confusion(cam, [T4, S4], px, 0, leds, 0.1, max_tilt=np.radians(89.0))
    narrow = ml_confusion(cam, [T4, S4], px, 0, leds, 0.1, max_tilt=np.radians(60.0))
    assert wide.alt_cost < 0.5 and narrow.alt_cost > 100.0 and narrow.true_cost < 1e-6


def test_collinear_views_are_not_confused(cam):
    """The L's column alone (4 collinear LEDs) has no PnP pose, and no other marker shows four
    collinear LEDs: identified, not confused."""
    m = default_markers()
    px = _view(cam, m[1], [0, 1, 2, 3], [0.2, 0.1, 0.0], noise=0.1)
    c = ml_confusion(cam, m, px, 1, [0, 1, 2, 3], 0.1)
    assert c.true_cost == np.inf and not c.confused


def test_confused_property():
    assert Confusion(5.0, 4.0, 1).confused and not Confusion(5.0, 6.0, 1).confused
    assert not Confusion(np.inf, np.inf, -1).confused
    assert Confusion(np.inf, 3.0, 2).confused


def test_bad_input(cam):
    m = default_markers()
    px = _view(cam, m[0], [0, 1, 2, 3], [0.0, 0.0, 0.0])
    with pytest.raises(InputError, match="true_leds"):
        ml_confusion(cam, m, px, 0, [0, 1, 2], 0.1)
    with pytest.raises(InputError, match="sigma_px"):
        ml_confusion(cam, m, px, 0, [0, 1, 2, 3], 0.0)
    with pytest.raises(InputError, match="true_marker"):
        ml_confusion(cam, m, px, 3, [0, 1, 2, 3], 0.1)
    with pytest.raises(InputError, match="n"):
        hypotheses(m, 3)
