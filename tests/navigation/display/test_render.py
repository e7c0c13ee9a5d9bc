"""The dashboard: blitted frames equal full redraws, the views layout, PNG output and
the errors of bad configuration or use."""

import dataclasses

import cv2
import numpy as np
import pytest

from navigation.display import style
from navigation.display.render import Dashboard, DashboardConfig, encode_png
from navigation.display.scene import DisplayState
from planning.errors import FileAccessError, InputError
from planning.plan import Implant

from .conftest import MM, find_colour, state, tip_in_ct


def test_blitted_frames_match_a_full_redraw(dash, phantom):
    rng = np.random.default_rng(11)
    # a wandering drill: slices move, states change, a dropout in the middle
    for k in range(8):
        xyz = rng.normal(0, 1.5, 3) * MM + np.array([0, 0, k * 1.2 * MM])
        st = state(phantom, tip_in_ct(phantom, *xyz, tilt=0.05 * k), stale=(k == 4))
        dash.update(st)
        blitted = dash.render().astype(int)
    full = dash.render(full=True).astype(int)
    diff = np.abs(blitted - full).max(axis=-1)
    # identical but for anti-aliasing where per-frame artists overlap static ones
    assert np.mean(diff > 40) < 0.002, np.mean(diff > 40)
    # no leftovers of earlier drill positions: exactly one tip marker per view
    for name in ("top", "front", "lateral"):
        box = dash.panel(name).bbox_pixels()
        assert find_colour(blitted.astype(np.uint8), style.TIP_RGB, box)[1] == pytest.approx(
            find_colour(full.astype(np.uint8), style.TIP_RGB, box)[1], abs=4
        )


def test_views_layout_has_the_four_views_and_the_banner(phantom):
    dash = Dashboard(DashboardConfig(layout="views", width_px=800, height_px=800, dpi=80))
    assert set(dash.panels) == {"banner", "top", "front", "lateral", "3d", "legend"}
    T = tip_in_ct(phantom, 0.0, 0.0, 1 * MM)
    dash.update(state(phantom, T))
    img = dash.render()
    assert img.shape == (800, 800, 4) and dash.size == (800, 800)
    for name in ("top", "front", "lateral", "3d"):
        found, n = find_colour(img, style.TIP_RGB, dash.panel(name).bbox_pixels())
        assert n > 10 and np.linalg.norm(found - dash.ct_to_pixel(name, T[:3, 3])) <= 1.5


def test_png_round_trip(dash, phantom, tmp_path):
    dash.update(state(phantom, tip_in_ct(phantom, 0.0, 0.0, 2 * MM)))
    frame = dash.render()
    path = dash.save_png(tmp_path / "frame.png")
    back = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(back, frame[..., :3])
    assert not list(tmp_path.glob(".*"))  # no temporary left behind
    with pytest.raises(FileAccessError, match="existing directory"):
        dash.save_png(tmp_path / "missing" / "frame.png")


def test_errors_of_use(phantom):
    dash = Dashboard(DashboardConfig(width_px=640, height_px=360, dpi=40))
    with pytest.raises(InputError, match="state"):
        dash.render()
    with pytest.raises(InputError, match="state"):
        dash.update({"T_ct_tip": np.eye(4)})
    with pytest.raises(InputError, match="panel: got sideways"):
        dash.panel("sideways")
    dash.update(state(phantom, None))
    with pytest.raises(InputError, match="panel: got bullseye"):
        dash.panel("bullseye").ct_to_pixel((0, 0, 0))
    with pytest.raises(InputError, match="frame"):
        encode_png(np.zeros((4, 4), np.uint8))


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"layout": "grid"}, "layout"),
        ({"width_px": 100}, "width_px"),
        ({"dpi": 72.5}, "dpi"),
        ({"view_size": 70.0}, "view_size"),  # mm given as m
        ({"slab": 0.0}, "slab"),
    ],
)
def test_bad_config(kw, field):
    with pytest.raises(InputError, match=field):
        DashboardConfig(**kw)


def test_switching_to_a_right_side_implant_rebuilds_the_scene(phantom):
    left = phantom.plan.implant()
    entry = left.entry + np.array([-12, 5, 0]) * MM
    right = Implant.from_axis(46, entry, (0, 0, -1), 10 * MM, 4 * MM)
    plan = dataclasses.replace(phantom.plan, implants=(left, right))
    dash = Dashboard(DashboardConfig(width_px=1280, height_px=720, dpi=80))
    dash.update(state(phantom, tip_in_ct(phantom, 0, 0, 2 * MM)))  # site 36 first
    dash.render()
    T = right.T_ct_path.copy()
    T[:3, 3] += np.array([0.0, 2.0, 0.0]) * MM
    dash.update(DisplayState(plan, site=46, volume=phantom.volume, T_ct_tip=T))
    img = dash.render()
    np.testing.assert_allclose(dash.panel("lateral").spec.toward_viewer, [-1, 0, 0])
    assert dash.panel("sagittal").flip_u
    for name in ("top", "front", "lateral", "3d", "axial", "sagittal"):
        found, n = find_colour(img, style.TIP_RGB, dash.panel(name).bbox_pixels())
        assert n > 10 and np.linalg.norm(found - dash.ct_to_pixel(name, T[:3, 3])) <= 1.5, name
    # seen from the patient's right, posterior (+y) is to the left of the screen
    p0 = dash.ct_to_pixel("lateral", T[:3, 3])
    p1 = dash.ct_to_pixel("lateral", T[:3, 3] + np.array([0, 5 * MM, 0]))
    assert p1[0] < p0[0]
    # the other planned implant (36) is now a safety structure drawn with its margin
    tubes = [t.name for t in dash.panel("axial")._tubes]
    assert "planned 36" in tubes
