"""Guidance read at a glance: the bullseye dot at the known offset, the drill axis at the
apex plane, the depth gauge level, and the colour of each state on screen."""

import matplotlib.colors as mcolors
import numpy as np
import pytest
from matplotlib.figure import Figure

from navigation.display import style
from navigation.display.guidance_view import Bullseye
from navigation.display.status import NavState
from planning.errors import InputError

from .conftest import MM, find_colour, state, tip_in_ct


def rgb(colour):
    return tuple(round(255 * c) for c in mcolors.to_rgb(colour))


def bullseye_mm_per_px(panel):
    x0, x1 = panel.ax.get_xlim()
    return (x1 - x0) / panel.ax.bbox.width


@pytest.mark.parametrize("offset_mm", [(1.0, 0.5), (-0.3, 0.0), (0.0, -2.2), (1.5, 1.5)])
def test_bullseye_dot_at_the_lateral_offset(dash, phantom, offset_mm):
    x, y = np.asarray(offset_mm) * MM
    st = state(phantom, tip_in_ct(phantom, x, y, 3 * MM))
    dash.update(st)
    img = dash.render()
    panel = dash.panel("bullseye")
    found, n = find_colour(img, style.TIP_RGB, panel.bbox_pixels())
    assert n >= 40
    assert np.linalg.norm(found - panel.path_to_pixel((x, y))) <= 1.5
    # independently of the transform: offset from the centre in mm, screen up = −path y
    centre = panel.path_to_pixel((0.0, 0.0))
    d_mm = (found - centre) * bullseye_mm_per_px(panel)
    np.testing.assert_allclose(d_mm, [offset_mm[0], offset_mm[1]], atol=0.06)
    assert np.hypot(*d_mm) == pytest.approx(st.figures.lateral / MM, abs=0.06)


def test_axis_ring_shows_the_angle_at_the_apex_plane(dash, phantom):
    tilt = np.radians(1.5)
    dash.update(state(phantom, tip_in_ct(phantom, 0.2 * MM, 0.0, 2 * MM, tilt=tilt)))
    dash.render()
    D = phantom.plan.implant().drill_depth
    ring_x, ring_y = dash.panel("bullseye").apex.get_data()
    expected = (0.2 * MM + (D - 2 * MM) * np.tan(tilt)) / MM
    assert ring_x[0] == pytest.approx(expected, abs=1e-9) and ring_y[0] == pytest.approx(0.0)


def test_far_offsets_are_pinned_to_the_rim(dash, phantom):
    dash.update(state(phantom, tip_in_ct(phantom, 8 * MM, -6 * MM, -10 * MM)))
    img = dash.render()
    panel = dash.panel("bullseye")
    x, y = panel.tip.get_data()
    assert np.hypot(x[0], y[0]) == pytest.approx(3.0)
    assert np.arctan2(y[0], x[0]) == pytest.approx(np.arctan2(6, 8))  # direction kept
    found, n = find_colour(img, style.TIP_RGB, panel.bbox_pixels())
    assert n > 10 and np.linalg.norm(found - panel.data_to_pixel((x[0], y[0]))) <= 2.0


CASES = [  # tip in path (x, y, z) [mm], tilt [deg], stale, expected state
    ((0.2, 0.1, 4.0), 1.0, False, NavState.ON_TRACK),
    ((0.8, 0.0, 4.0), 0.0, False, NavState.OFF_TRACK),
    ((0.0, 0.0, 4.0), 3.0, False, NavState.OFF_TRACK),
    ((0.1, 0.0, 9.9), 0.0, False, NavState.NEAR_DEPTH),  # planned 10.5: 0.6 remaining
    ((0.1, 0.0, 10.9), 0.0, False, NavState.PAST_DEPTH),
    ((0.1, 0.0, 4.0), 0.0, True, NavState.TRACKING_LOST),
]


@pytest.mark.parametrize(("xyz", "tilt", "stale", "expected"), CASES)
def test_colour_state_on_screen(dash, phantom, xyz, tilt, stale, expected):
    T = tip_in_ct(phantom, *(np.asarray(xyz) * MM), tilt=np.radians(tilt))
    verdict = dash.update(state(phantom, T, stale=stale))
    img = dash.render()
    assert verdict.state is expected
    colour = rgb(expected.colour)
    banner = dash.panel("banner")
    c0, r0, _, _ = banner.bbox_pixels()
    corner = img[r0 + 3 : r0 + 8, c0 + 3 : c0 + 8, :3].reshape(-1, 3)
    assert np.all(np.abs(corner.astype(int) - colour) <= 2), (corner[0], colour)
    # the bullseye rim carries the same colour
    assert find_colour(img, colour, dash.panel("bullseye").bbox_pixels(), tol=3)[1] > 300
    text = dash.panel("banner").text.get_text()
    assert text.startswith(expected.banner)
    values = dash.panel("numbers").values
    if stale:
        assert values["LATERAL"].get_text().endswith("(last)")
        assert values["LATERAL"].get_color() == style.DIM_TEXT
    else:
        lat_colour = style.OK_VALUE if np.hypot(*xyz[:2]) <= 0.5 else style.BAD_VALUE
        assert values["LATERAL"].get_color() == lat_colour
        assert values["LATERAL"].get_text() == f"{np.hypot(*xyz[:2]):.2f} mm"


@pytest.mark.parametrize("depth_mm", [0.0, 3.0, 7.5, 10.2])
def test_depth_gauge_fills_to_the_depth(dash, phantom, depth_mm):
    dash.update(state(phantom, tip_in_ct(phantom, 0.1 * MM, 0.0, depth_mm * MM)))
    img = dash.render()
    panel = dash.panel("depth")
    colour = rgb(dash.verdict.state.colour)
    _, r0, _, r1 = panel.bbox_pixels()
    col = int(panel.data_to_pixel((0.5, 0.0))[0])
    column = np.all(np.abs(img[r0:r1, col, :3].astype(int) - colour) <= 3, axis=1)
    rows = np.nonzero(column)[0] + r0
    top = panel.data_to_pixel((0.5, 0.0))[1]
    bottom = panel.data_to_pixel((0.5, depth_mm))[1]
    if depth_mm == 0.0:
        assert len(rows) <= 2
    else:
        assert rows.min() == pytest.approx(top, abs=2.0)
        assert rows.max() == pytest.approx(bottom, abs=2.5)


def test_bad_bullseye_rings():
    ax = Figure().add_subplot()
    with pytest.raises(InputError, match="bullseye rings"):
        Bullseye(ax, rings=(0.5, 1.0), outer=3.0)  # mm given as m


def test_uncertainty_shows_as_plus_minus_and_an_ellipse(dash, phantom):
    """A known covariance (σ 0.4 mm across x, 0.2 mm across y, 0.3 mm along the axis): the
    numbers carry the 95 % bounds and the target view the 95 % ellipse about the tip."""
    from navigation.guidance.uncertainty import CHI2_95, TipUncertainty

    cov = np.diag([0.4, 0.2, 0.3]) ** 2 * MM**2
    u = TipUncertainty(cov, {})
    x, y = 0.5 * MM, -0.25 * MM
    dash.update(state(phantom, tip_in_ct(phantom, x, y, 3 * MM), uncertainty=u))
    dash.render()
    numbers = dash.panel("numbers")
    assert numbers.values["LATERAL"].get_text().endswith(f"± {u.lateral_95 / MM:.2f} mm")
    assert f"± {1.959964 * 0.3:.2f} mm" in numbers.values["DEPTH"].get_text()
    ell = dash.panel("bullseye").ellipse
    xs, ys = np.asarray(ell.get_xdata()), np.asarray(ell.get_ydata())
    k = np.sqrt(CHI2_95[2])
    assert xs.max() - xs.min() == pytest.approx(2 * k * 0.4, rel=1e-3)
    assert ys.max() - ys.min() == pytest.approx(2 * k * 0.2, rel=1e-3)
    centre = ((xs.max() + xs.min()) / 2, (ys.max() + ys.min()) / 2)
    assert centre == pytest.approx((x / MM, -y / MM), abs=1e-6)  # screen up = −path y
    # without an uncertainty: no ellipse, no ±
    dash.update(state(phantom, tip_in_ct(phantom, x, y, 3 * MM)))
    dash.render()
    assert "±" not in numbers.values["LATERAL"].get_text() and len(ell.get_xdata()) == 0


@pytest.mark.parametrize(("depth_mm", "top", "bottom"), [(-30.0, "▲ 30.0 mm above", ""),
                                                         (-6.0, "", ""),
                                                         (16.0, "", "▼ 16.0 mm deep")])  # fmt: skip
def test_depth_gauge_covers_the_approach_and_says_when_off_scale(
    dash, phantom, depth_mm, top, bottom
):
    dash.update(state(phantom, tip_in_ct(phantom, 0.1 * MM, 0.0, depth_mm * MM)))
    dash.render()
    panel = dash.panel("depth")
    assert panel.off_top.get_text() == top and panel.off_bottom.get_text() == bottom
    lo, hi = panel.ax.get_ylim()[1], panel.ax.get_ylim()[0]
    assert lo == pytest.approx(-10.0) and hi > phantom.plan.implant().drill_depth / MM
    level = panel.level.get_ydata()[0]
    assert level == pytest.approx(float(np.clip(depth_mm, lo, hi)))


def test_depth_gauge_target_zone_must_fit_in_the_near_band():
    from navigation.display.guidance_view import DepthGauge

    with pytest.raises(InputError, match="target"):
        DepthGauge(Figure().add_subplot(), near=0.4 * MM, target=0.5 * MM)
