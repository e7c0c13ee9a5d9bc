"""The four views rendered for known poses: the tip marker lands on the pixel the view's
projection gives, the views' orientation is the documented one, the digitizer is drawn, and
a stale pose is never drawn as current."""

import numpy as np
import pytest

from navigation.display import style
from planning import se3

from .conftest import MM, find_colour, state, tip_in_ct

VIEWS = ("top", "front", "lateral", "3d")
POSES = [  # tip (x, y, z) in path [m], tilt [rad], azimuth [rad]
    ((0.0, 0.0, 0.0), 0.0, 0.0),
    ((1.2 * MM, -0.8 * MM, 4.0 * MM), 0.06, 0.7),
    ((-3.0 * MM, 2.0 * MM, -6.0 * MM), 0.25, -2.0),
]


def render(dash, st):
    dash.update(st)
    return dash.render()


@pytest.mark.parametrize(("xyz", "tilt", "azimuth"), POSES)
def test_tip_marker_lands_on_the_projected_pixel(dash, phantom, xyz, tilt, azimuth):
    T = tip_in_ct(phantom, *xyz, tilt=tilt, azimuth=azimuth)
    img = render(dash, state(phantom, T))
    for name in VIEWS:
        panel = dash.panel(name)
        found, n = find_colour(img, style.TIP_RGB, panel.bbox_pixels())
        assert n >= 20, f"{name}: tip marker not drawn"
        expected = dash.ct_to_pixel(name, T[:3, 3])
        assert np.linalg.norm(found - expected) <= 1.5, (name, found, expected)


def _scale(panel):
    """Pixels per mm of a 2-D view, from its axes box and limits (not its transform)."""
    x0, x1 = panel.ax.get_xlim()
    return panel.ax.bbox.width / (x1 - x0)


@pytest.mark.parametrize(
    ("name", "move", "expected_dir"),
    [
        ("top", (5, 0, 0), (1, 0)),  # patient left → right
        ("top", (0, 5, 0), (0, -1)),  # posterior → up (row decreases)
        ("front", (5, 0, 0), (1, 0)),
        ("front", (0, 0, 5), (0, -1)),  # superior → up
        ("lateral", (0, 5, 0), (1, 0)),  # left side: posterior → right
        ("lateral", (0, 0, -5), (0, 1)),  # inferior → down
    ],
)
def test_view_orientation_and_scale(dash, phantom, name, move, expected_dir):
    T = tip_in_ct(phantom, 0.0, 0.0, 2 * MM)
    img0 = render(dash, state(phantom, T))
    p0, _ = find_colour(img0, style.TIP_RGB, dash.panel(name).bbox_pixels())
    T1 = se3.make_transform(None, np.asarray(move) * MM) @ T
    img1 = render(dash, state(phantom, T1))
    p1, _ = find_colour(img1, style.TIP_RGB, dash.panel(name).bbox_pixels())
    # 5 mm on screen, within one pixel (markers snap to the pixel grid)
    expected = 5.0 * _scale(dash.panel(name)) * np.asarray(expected_dir)
    np.testing.assert_allclose(p1 - p0, expected, atol=1.0)


def test_digitizer_is_drawn_where_it_is(dash, phantom):
    imp = phantom.plan.implant()
    T_d = se3.frame_from_z((0.3, 0.2, -1.0), imp.entry + np.array([6, 4, 3]) * MM)
    img = render(dash, state(phantom, None, T_ct_dtip=T_d))
    for name in VIEWS:
        found, n = find_colour(img, style.DTIP_RGB, dash.panel(name).bbox_pixels())
        assert n >= 15, name
        assert np.linalg.norm(found - dash.ct_to_pixel(name, T_d[:3, 3])) <= 1.5, name


def test_stale_pose_is_ghosted_and_tracking_lost_shown(dash, phantom):
    T = tip_in_ct(phantom, 0.5 * MM, 0.2 * MM, 3 * MM)
    fresh = render(dash, state(phantom, T))
    stale = render(dash, state(phantom, T, stale=True))
    none = render(dash, state(phantom, None))
    for name in VIEWS:
        box = dash.panel(name).bbox_pixels()
        assert find_colour(fresh, style.TIP_RGB, box)[1] > 0
        assert find_colour(fresh, (255, 48, 48), box, tol=8)[1] == 0  # no lost text
        assert find_colour(stale, style.TIP_RGB, box, tol=40)[1] == 0, name  # not as current
        assert find_colour(stale, (255, 48, 48), box, tol=8)[1] > 50, name  # TRACKING LOST
        # the ghost of the last pose is drawn (differs from a frame without any pose)
        c, r = dash.ct_to_pixel(name, T[:3, 3]).astype(int)
        patch = (slice(r - 6, r + 7), slice(c - 6, c + 7))
        assert np.abs(stale[patch].astype(int) - none[patch].astype(int)).max() > 40, name
    banner = dash.panel("banner").bbox_pixels()
    assert find_colour(stale, (90, 90, 90), banner, tol=3)[1] > 1000


def test_the_plan_is_drawn_over_the_handpiece_in_top(dash, phantom):
    """Seen from above the handpiece covers the implant; its outline stays visible."""
    T = tip_in_ct(phantom, 0.0, 0.0, -3 * MM)  # drill upright over the entry
    img = render(dash, state(phantom, T))
    top = dash.panel("top")
    green = tuple(int(c, 16) for c in (style.IMPLANT[1:3], style.IMPLANT[3:5], style.IMPLANT[5:7]))
    head = top.head.get_path().vertices
    lo, hi = head.min(axis=0), head.max(axis=0)
    corners = top.data_to_pixel(np.array([lo, hi]))
    box = (int(corners[:, 0].min()), int(corners[:, 1].min()),
           int(corners[:, 0].max()) + 1, int(corners[:, 1].max()) + 1)  # fmt: skip
    _, n = find_colour(img, green, box, tol=20)
    assert n >= 20
    anims = top.animated_artists
    assert anims.index(top.plan_over) > max(anims.index(top.head), anims.index(top.body))
