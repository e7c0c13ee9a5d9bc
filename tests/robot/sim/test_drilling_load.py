"""robot.sim.drilling_load and World.set_deflection: the compliant arm under the drilling load."""

import numpy as np
import pytest

from planning.errors import InputError
from robot.sim.drilling_load import DrillingLoad
from robot.sim.world import World

AXIS = np.array([0.0, 0.0, -1.0])
BUCCAL = np.array([1.0, 0.0, 0.2])


def test_the_force_is_thrust_while_cutting_and_lateral_on_the_crest():
    load = DrillingLoad(5e-5, thrust=15.0, lateral=3.0, crest_depth=1e-3, ramp_depth=0.5e-3)
    np.testing.assert_allclose(load.force_on_tip(0.25e-3, True, AXIS, BUCCAL), (3, 0, 7.5))
    np.testing.assert_allclose(load.force_on_tip(5e-3, True, AXIS, BUCCAL), (0, 0, 15))
    assert not np.any(load.force_on_tip(5e-3, False, AXIS, BUCCAL))  # not feeding
    assert not np.any(load.force_on_tip(-1e-3, True, AXIS, BUCCAL))  # above the bone
    assert not DrillingLoad(0.0, 15.0, 3.0).active


def test_the_links_deflect_and_the_encoders_do_not():
    with World() as w:
        w.step(50)
        p0, q0 = w.link_pose("tip")[:3, 3], w.joint_state().q
        J = w.tip_jacobian()
        d = 5e-5 * J.T @ np.array([0.0, 0.0, 15.0])
        w.set_deflection(d)
        w.step(300)
        np.testing.assert_allclose(w.link_pose("tip")[:3, 3] - p0, J @ d, atol=5e-6)
        np.testing.assert_allclose(w.joint_state().q, q0, atol=1e-7)
        with pytest.raises(InputError, match="deflection"):
            w.set_deflection(np.zeros(3))


def test_bad_settings_are_refused():
    with pytest.raises(InputError, match="thrust"):
        DrillingLoad(1e-5, thrust=-1.0)
    with pytest.raises(InputError, match="tau"):
        DrillingLoad(1e-5, tau=0.0)
