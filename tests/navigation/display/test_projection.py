"""View directions, the window, the MIP backgrounds and the bone-surface cloud."""

import numpy as np
import pytest

from navigation.display.projection import (
    FRONT,
    LATERAL_LEFT,
    LATERAL_RIGHT,
    TOP,
    ViewSpec,
    Window,
    _mip_resampled,
    mip,
    surface_points,
    views_for,
)
from planning.errors import InputError
from planning.plan import Implant

MM = 1e-3


def test_views_are_unmirrored_pictures_from_the_named_side():
    np.testing.assert_allclose(TOP.toward_viewer, [0, 0, 1])  # viewer above (superior)
    np.testing.assert_allclose(FRONT.toward_viewer, [0, -1, 0])  # viewer anterior (LPS: −y)
    np.testing.assert_allclose(LATERAL_LEFT.toward_viewer, [1, 0, 0])  # patient's left
    np.testing.assert_allclose(LATERAL_RIGHT.toward_viewer, [-1, 0, 0])


def test_lateral_view_follows_the_side(phantom):
    assert views_for(phantom.plan.implant())[2] is LATERAL_LEFT
    right = Implant.from_axis(46, (0.0, -0.04, -0.06), (0, 0, -1), 10 * MM, 4 * MM)
    assert views_for(right)[2] is LATERAL_RIGHT


def test_bad_view_spec_and_window(phantom):
    with pytest.raises(InputError, match="view 'odd'"):
        ViewSpec("odd", (1, 0, 0), (1, 0, 0))
    with pytest.raises(InputError, match="view_size"):
        Window.around(phantom.plan.implant(), 70.0)  # mm given as m


@pytest.mark.parametrize("spec", [TOP, FRONT, LATERAL_LEFT, LATERAL_RIGHT])
def test_mip_shows_the_fiducial_beads_where_they_project(phantom, spec):
    window = Window.around(phantom.plan.implant(), 70 * MM)
    bg = mip(phantom.volume, spec, window)
    W = bg.image.shape[1]
    x0, x1, y0, y1 = bg.extent
    assert x1 > x0 and y1 > y0
    px = (x1 - x0) / W
    for bead in phantom.plan.fiducial_points():
        h, v = spec.project(bead)
        c, r = int((h - x0) / px), int((v - y0) / px)
        assert bg.image[r, c] > 2000  # bead (3000 HU) is the brightest thing on its ray
    # the fast (axis-aligned) path agrees with generic resampling
    slow = _mip_resampled(phantom.volume, spec, window, 140)
    sh, sw = slow.image.shape
    spx = (slow.extent[1] - slow.extent[0]) / sw
    hs = slow.extent[0] + (np.arange(sw) + 0.5) * spx  # pixel centres of the resampled MIP
    vs = slow.extent[2] + (np.arange(sh) + 0.5) * spx
    keep_h, keep_v = (hs > x0 + px) & (hs < x1 - px), (vs > y0 + px) & (vs < y1 - px)
    cols = ((hs[keep_h] - x0) / px).astype(int)
    rows = ((vs[keep_v] - y0) / px).astype(int)
    fast = bg.image[np.ix_(rows, cols)]
    ref = slow.image[np.ix_(keep_v, keep_h)]
    assert fast.size > 1000
    assert np.median(np.abs(fast - ref)) < 60.0


def test_surface_points_lie_on_bone(phantom):
    window = Window.around(phantom.plan.implant(), 70 * MM)
    pts = surface_points(phantom.volume, window, max_points=800)
    assert 700 <= len(pts) <= 800
    hu = phantom.volume.sample(pts, order=0)
    assert np.all(hu > 800)
    assert np.all(np.abs(pts - window.center) <= window.half + 1e-9)
    again = surface_points(phantom.volume, window, max_points=800)
    np.testing.assert_array_equal(pts, again)  # seeded
