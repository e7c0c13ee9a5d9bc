"""Safety-structure overlays: core and margin band at the right distances."""

import numpy as np

from navigation.display import style
from navigation.display.overlay import overlay_rgba, safety_tubes
from navigation.display.projection import TOP

MM = 1e-3


def test_nerve_core_and_margin_band_in_a_plane(phantom):
    plan, imp = phantom.plan, phantom.plan.implant()
    tubes = safety_tubes(plan, imp)
    nerve = plan.safety.nerves[0]
    names = [t.name for t in tubes]
    assert names[0] == nerve.name and len(tubes) == 1 + len(plan.safety.obstacles)
    # points offset horizontally from a canal centre point, in 3-D
    c = nerve.points[2]  # far from the roots
    r, m = nerve.radius, plan.safety.margins.nerve
    offsets = np.array([0.5 * r, 0.99 * r, r + 0.5 * m, r + m + 0.3 * MM])
    pts = c + offsets[:, None] * np.array([-1.0, 0.0, 0.0])
    rgba = overlay_rgba(pts, (1, 4), tubes)[0]
    np.testing.assert_allclose(rgba[0], style.NERVE, atol=1e-6)
    np.testing.assert_allclose(rgba[1], style.NERVE, atol=1e-6)
    np.testing.assert_allclose(rgba[2], style.NERVE_MARGIN, atol=1e-6)
    assert rgba[3, 3] == 0.0  # beyond the margin: transparent


def test_projected_tubes_in_the_top_view(phantom):
    plan, imp = phantom.plan, phantom.plan.implant()
    tubes = safety_tubes(plan, imp)
    nerve = plan.safety.nerves[0]
    h, v = TOP.project(nerve.points[14])
    pts = np.array([[h, v], [h + nerve.radius * 0.5, v], [h + 40 * MM, v]])
    rgba = overlay_rgba(pts, (1, 3), tubes, project=TOP.project)[0]
    np.testing.assert_allclose(rgba[0], style.NERVE, atol=1e-6)
    np.testing.assert_allclose(rgba[1], style.NERVE, atol=1e-6)
    assert rgba[2, 3] == 0.0
