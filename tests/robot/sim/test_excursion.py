"""The campaigns' excursion: the TRUE tip off the planned axis below the surface, less the
drill's radius."""

import numpy as np
import pytest

from planning.errors import InputError
from planning.se3 import from_rotvec
from robot.sim.excursion import DRILL_RADIUS, ExcursionMeter, excursion, excursion_in_ct


def test_only_below_the_surface_and_beyond_the_radius_counts():
    path = np.array([[5e-3, 0, -1e-3], [0.2e-3, 0, 1e-3], [0, 1.8e-3, 2e-3], [0.5e-3, 0, 3e-3]])
    assert excursion(path) == pytest.approx(1.8e-3 - DRILL_RADIUS)  # the 5 mm is above bone
    assert excursion(path[:2]) == 0.0  # within the radius
    assert excursion(path, radius=0.0) == pytest.approx(1.8e-3)
    assert excursion(np.zeros((0, 3))) == 0.0
    m = ExcursionMeter()
    for p in path:
        m.add(p)
    assert m.value == pytest.approx(excursion(path))
    with pytest.raises(InputError, match="radius"):
        excursion(path, radius=-1.0)


def test_in_ct_against_the_plan():
    T = from_rotvec((0.3, -0.2, 0.1))
    T[:3, 3] = (0.01, 0.02, -0.005)
    local = np.array([[1.5e-3, 0.0, 2e-3], [0.0, 0.0, -3e-3]])
    ct = local @ T[:3, :3].T + T[:3, 3]
    assert excursion_in_ct(ct, T) == pytest.approx(0.5e-3)
