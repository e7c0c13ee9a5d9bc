"""CT slices: through the tip when it is near the entry, through the entry otherwise; the
tip marker drawn in the slice that contains it; the oblique slice contains the planned axis."""

import numpy as np
import pytest

from navigation.display import style
from navigation.display.render import Dashboard
from planning.errors import InputError

from .conftest import MM, find_colour, state, tip_in_ct

ORTHO = ("axial", "coronal", "sagittal")
PINK = (0xF4, 0xB6, 0xF4)


def test_slices_pass_through_a_near_tip_and_show_it(dash, phantom):
    T = tip_in_ct(phantom, 1.1 * MM, -0.7 * MM, 5.3 * MM, tilt=0.05)
    dash.update(state(phantom, T))
    img = dash.render()
    px = float(np.min(phantom.volume.spacing))
    for name in ORTHO:
        panel = dash.panel(name)
        _, dist = panel.slice.ct_to_pixel(T[:3, 3])
        assert abs(float(dist)) <= px / 2 + 1e-12, name  # the plane contains the tip
        found, n = find_colour(img, style.TIP_RGB, panel.bbox_pixels())
        assert n >= 20, name
        assert np.linalg.norm(found - dash.ct_to_pixel(name, T[:3, 3])) <= 1.5, name
        # the slice image is the CT resampled in that plane
        centre_uv = np.array(panel.slice.shape[::-1]) // 2
        p = panel.slice.pixel_to_ct(centre_uv.astype(float))
        assert panel.slice.image[centre_uv[1], centre_uv[0]] == pytest.approx(
            float(phantom.volume.sample(p)), abs=1e-3
        )


def test_slices_stay_at_the_entry_while_the_tip_is_far(dash, phantom):
    imp = phantom.plan.implant()
    T = tip_in_ct(phantom, 12 * MM, 9 * MM, -5 * MM)  # 15.8 mm from the entry
    dash.update(state(phantom, T))
    img = dash.render()
    for name in ORTHO:
        panel = dash.panel(name)
        assert abs(float(panel.slice.ct_to_pixel(imp.entry)[1])) < 1e-9, name
        box = panel.bbox_pixels()
        assert find_colour(img, style.TIP_RGB, box)[1] == 0, name  # not in this slice
        found, n = find_colour(img, PINK, box, tol=6)  # drawn as projected, off-plane
        assert n >= 10 and np.linalg.norm(found - dash.ct_to_pixel(name, T[:3, 3])) <= 2.0


def test_tracking_lost_keeps_the_last_plane_and_ghosts_the_tip(dash, phantom):
    T = tip_in_ct(phantom, 0.0, 0.0, 3 * MM)
    dash.update(state(phantom, T))
    dash.render()
    before = {n: dash.panel(n).slice.T_ct_plane.copy() for n in ORTHO}
    T2 = tip_in_ct(phantom, 0.0, 0.0, 8 * MM)
    dash.update(state(phantom, T2, stale=True))
    img = dash.render()
    for name in ORTHO:
        np.testing.assert_array_equal(dash.panel(name).slice.T_ct_plane, before[name])
        assert find_colour(img, style.TIP_RGB, dash.panel(name).bbox_pixels(), tol=40)[1] == 0


def test_oblique_slices_contain_the_planned_axis(dash, phantom):
    imp = phantom.plan.implant()
    T = tip_in_ct(phantom, 0.0, 0.4 * MM, 6 * MM)  # 0.4 mm off the x–z plane, on the y–z one
    dash.update(state(phantom, T))
    img = dash.render()
    for name in ("oblique", "oblique90"):
        sl = dash.panel(name).slice
        uv, d = sl.ct_to_pixel(np.stack([imp.entry, imp.drill_end]))
        u, v = uv[:, 0], uv[:, 1]
        np.testing.assert_allclose(d, 0.0, atol=1e-12)
        np.testing.assert_allclose(u, (sl.shape[1] - 1) / 2, atol=1e-9)  # axis in the middle
        assert v[1] > v[0]  # the axis points down the image
        found, n = find_colour(img, style.TIP_RGB, dash.panel(name).bbox_pixels())
        assert n >= 20 and np.linalg.norm(found - dash.ct_to_pixel(name, T[:3, 3])) <= 1.5
    # 0°: normal is −path y, so the tip is 0.4 mm off it
    assert float(dash.panel("oblique").slice.ct_to_pixel(T[:3, 3])[1]) == pytest.approx(-0.4 * MM)


def test_without_ct_the_slices_are_blank(phantom):
    dash = Dashboard()
    T = tip_in_ct(phantom, 0.0, 0.0, 2 * MM)
    dash.update(state(phantom, T, volume=None))
    img = dash.render()
    box = dash.panel("axial").bbox_pixels()
    assert find_colour(img, style.TIP_RGB, box)[1] == 0
    assert find_colour(img, style.TIP_RGB, dash.panel("top").bbox_pixels())[1] > 0
    with pytest.raises(InputError, match="slice"):
        dash.ct_to_pixel("axial", T[:3, 3])


def test_slice_captions_name_the_direction_and_agree_with_depth(dash, phantom):
    """At depth the axial plane lies below the entry: the caption says so in words (I for
    inferior on a lower jaw), with the same magnitude as the plane's offset."""
    imp = phantom.plan.implant()
    T = tip_in_ct(phantom, 0.0, 0.0, 8 * MM)
    dash.update(state(phantom, T))
    dash.render()
    axial = dash.panel("axial")
    dz = (T[2, 3] - imp.entry[2]) / MM
    assert dz < -5  # the implant goes down into the mandible
    text = axial.caption.get_text()
    assert "+" not in text and "-" not in text
    assert f"{abs(dz):.1f} mm I of the entry" in text


def test_slices_carry_orientation_letters_and_a_5_mm_scale_bar(dash, phantom):
    dash.update(state(phantom, tip_in_ct(phantom, 0.0, 0.0, 2 * MM)))
    dash.render()
    axial = dash.panel("axial")
    letters = [a.get_text() for a in axial._marks if hasattr(a, "get_text")]
    assert letters[:4] == ["L", "R", "P", "A"]  # like the top view
    bar = next(a for a in axial._marks if hasattr(a, "get_xdata"))
    x = bar.get_xdata()
    assert abs(x[1] - x[0]) * axial.slice.pixel_size == pytest.approx(5 * MM)
