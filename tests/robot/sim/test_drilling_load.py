"""robot.sim.drilling_load and World.set_deflection: the compliant arm under the drilling load."""

import numpy as np
import pytest

from planning.errors import InputError
from robot.sim.drilling_load import DrillingLoad, HoleWall
from robot.sim.world import World

AXIS = np.array([0.0, 0.0, -1.0])
BUCCAL = np.array([1.0, 0.0, 0.2])


def test_the_force_is_thrust_while_cutting_and_lateral_on_the_crest():
    load = DrillingLoad(5e-5, thrust=15.0, lateral=3.0, crest_depth=1e-3, ramp_depth=0.5e-3)
    np.testing.assert_allclose(load.force_on_tip(0.25e-3, True, AXIS, BUCCAL), (3, 0, 7.5))
    np.testing.assert_allclose(load.force_on_tip(5e-3, True, AXIS, BUCCAL), (0, 0, 15))
    assert not np.any(load.force_on_tip(5e-3, False, AXIS, BUCCAL))  # not feeding
    assert not np.any(load.force_on_tip(-1e-3, True, AXIS, BUCCAL))  # above the bone
    assert DrillingLoad(0.0, 15.0, 3.0).active  # rigid: the force still computed (the sensor)
    assert not DrillingLoad(0.0, 0.0, 0.0).active  # no force at all (the ideal model)


class FakeWorld:
    """What DrillingLoad.apply reads of a world: dt, the deflection it is given."""

    dt = 1e-3

    def __init__(self):
        self.deflections = []

    def set_deflection(self, d):
        self.deflections.append(d)

    def tip_jacobian(self):
        return np.eye(3, 7)


def test_bone_pushed_onto_the_bur_faster_than_the_feed_pushes_back():
    """The contact force: contact_gain (thrust / feed_rate) × the depth rate above the feed,
    whatever moves (here the tip, driven at 3× the feed); none at the feed, none above bone;
    a rigid arm is never deflected."""
    load = DrillingLoad(0.0, thrust=15.0, lateral=0.0, feed_rate=2e-3)
    assert load.contact_gain == pytest.approx(7500.0)
    assert load.contact_force(2e-3) == 0.0 and load.contact_force(6e-3) == pytest.approx(30.0)
    w, T = FakeWorld(), np.eye(4)
    entry, axis = np.zeros(3), np.array([0.0, 0.0, 1.0])
    for k in range(400):  # 6 mm/s into bone from 1 mm deep: the contact settles at 30 N
        F = load.apply(w, T, entry, axis, False, p_tip=np.array([0.0, 0.0, 1e-3 + 6e-6 * k]))
    assert load.contact == pytest.approx(30.0, rel=1e-3) and F[2] == pytest.approx(-30.0, rel=1e-3)
    assert not w.deflections
    for k in range(600):  # at the feed rate: it fades
        load.apply(w, T, entry, axis, False, p_tip=np.array([0.0, 0.0, 2e-3 + 2e-6 * k]))
    assert load.contact < 1e-6
    load2 = DrillingLoad(0.0, thrust=15.0, feed_rate=2e-3)
    for k in range(100):  # above the entry plane: nothing to push on
        load2.apply(w, T, entry, axis, False, p_tip=np.array([0.0, 0.0, -1e-3 + 6e-6 * k]))
    assert load2.contact == 0.0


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
    with pytest.raises(InputError, match="feed_rate"):
        DrillingLoad(1e-5, feed_rate=0.0)


class SpringWorld(FakeWorld):
    """A compliant fake: the last deflection moves the tip by J·δq (J = I₃ on 3 joints)."""

    joint_indices = (0, 1, 2)

    def tip_jacobian(self):
        return np.eye(3)

    def tip(self, p_cmd):
        d = self.deflections[-1] if self.deflections else np.zeros(3)
        return p_cmd + d


def test_on_a_compliant_arm_the_contact_is_a_stable_series_spring_and_damper():
    """Driven at 3× the feed on a 5e-5 m/N arm: the contact force rises at ≈ v / c at first and
    settles at contact_gain × (v − feed) with the time constant 25 ms + 7500 × 5e-5 = 0.4 s,
    without the oscillation an explicit step on the deflected tip's rate gives."""
    load = DrillingLoad(5e-5, thrust=15.0, lateral=0.0, feed_rate=2e-3)
    w, T = SpringWorld(), np.eye(4)
    entry, axis = np.zeros(3), np.array([0.0, 0.0, 1.0])
    f = []
    for k in range(3000):
        p = w.tip(np.array([0.0, 0.0, 1e-3 + 6e-6 * k]))
        load.apply(w, T, entry, axis, False, p_tip=p)
        f.append(load.contact)
    f = np.array(f)
    assert np.all(np.diff(f[1:]) >= -1e-9)  # monotonic: no oscillation
    tau = load.contact_tau + 7500.0 * 5e-5
    assert f[376] == pytest.approx(30.0 * (1 - np.exp(-0.376 / tau)), rel=0.02)
    assert f[-1] == pytest.approx(30.0, rel=0.01)


def _drilled(wall, depth=2e-3, steps=41):
    """A hole drilled straight down the path's z to ``depth``."""
    for d in np.linspace(0.0, depth, steps):
        wall.evaluate(np.array([0.0, 0.0, d]), np.array([0.0, 0.0, 1.0]), np.eye(4))
    return wall


def test_the_hole_wall_pushes_the_bur_back_elastically_beyond_the_clearance():
    """Known answer: 2 mm engaged at 56 N/mm² in series with the bur's 140 N/mm →
    k = 112/(1 + 112/140) = 62.2 N/mm; a 0.1 mm shift beyond 0.02 mm of play → 4.98 N back."""
    wall = _drilled(HoleWall())
    z = np.array([0.0, 0.0, 1.0])
    assert not np.any(wall.evaluate(np.array([0.0, 0.0, 2e-3]), z, np.eye(4)))  # in its hole
    F = wall.evaluate(np.array([0.01e-3, 0.0, 2e-3]), z, np.eye(4))
    assert not np.any(F) and not wall.contact  # within the clearance
    F = wall.evaluate(np.array([0.0, 0.1e-3, 2e-3]), z, np.eye(4))
    k = 5.6e7 * 2e-3 / (1.0 + 5.6e7 * 2e-3 / 1.4e5)
    np.testing.assert_allclose(F, (0.0, -k * 0.08e-3, 0.0), rtol=1e-9)
    assert wall.cut == 0.0
    F2 = wall.evaluate(np.array([0.0, 0.1e-3, 2e-3]), z, np.eye(4), series_compliance=1e-5)
    assert 0.0 < -F2[1] < -F[1]  # a compliant arm in series: softer


def test_above_the_side_cutting_force_the_wall_is_cut_and_the_hole_widens():
    wall = _drilled(HoleWall())
    z = np.array([0.0, 0.0, 1.0])
    F = wall.evaluate(np.array([0.5e-3, 0.0, 2e-3]), z, np.eye(4))
    assert F[0] == pytest.approx(-7.8e3 * 2e-3)  # capped: 7.8 N/mm × 2 mm engaged
    k = 5.6e7 * 2e-3 / (1.0 + 5.6e7 * 2e-3 / 1.4e5)
    # the hole's centre moved so that the bur sits at the elastic limit
    assert wall.cut == pytest.approx(0.5e-3 - 2e-5 - 7.8e3 * 2.5e-4 / (k / 8), rel=1e-6)
    back = wall.evaluate(np.array([0.0, 0.0, 2e-3]), z, np.eye(4))  # where the hole was
    assert back[0] > 0.0  # the widened hole's wall came with it (moving-centre model)
    assert not np.any(wall.evaluate(np.array([0.5e-3, 0.0, -1e-4]), z, np.eye(4)))  # out
    wall.reset()
    assert wall.cut == 0.0 and np.isnan(wall.centres).all()


def test_a_tilted_shank_touches_the_wall_near_the_surface():
    """The drill tilted about its tip in a straight hole: the shank at the surface presses
    the wall, the tip does not — the force points back toward the hole's axis."""
    wall = _drilled(HoleWall())
    z = np.array([np.sin(0.05), 0.0, np.cos(0.05)])  # 2.9°: the shank at 0 mm is 0.1 mm off
    F = wall.evaluate(np.array([0.0, 0.0, 2e-3]), z, np.eye(4))
    assert F[0] > 0.0 and F[1] == 0.0 and F[2] == 0.0


@pytest.mark.parametrize(
    "field,value", [("stiffness", -1.0), ("bur_stiffness", 0.0), ("bin", 0.0),
                    ("clearance", float("nan")), ("side_cutting", "x")],
)  # fmt: skip
def test_bad_wall_parameters_are_refused(field, value):
    with pytest.raises(InputError, match=rf"HoleWall\.{field}"):
        HoleWall(**{field: value})


class TipWorld(FakeWorld):
    """FakeWorld with the tip link's pose (the drill along base z)."""

    joint_indices = range(7)

    def link_pose(self, name):
        return np.eye(4)


def test_the_wall_force_joins_the_load_the_sensor_reads_and_deflects_the_arm():
    load = DrillingLoad(5e-5, thrust=0.0, lateral=0.0, contact_gain=0.0, wall=HoleWall())
    w, T = TipWorld(), np.eye(4)
    entry, axis = np.zeros(3), np.array([0.0, 0.0, 1.0])
    for d in np.linspace(0.0, 2e-3, 41):
        load.apply(w, T, entry, axis, True, p_tip=np.array([0.0, 0.0, d]))
    assert not np.any(load.force)
    F = load.apply(w, T, entry, axis, True, p_tip=np.array([0.1e-3, 0.0, 2e-3]))
    assert F[0] < -1.0 and np.allclose(F, load.wall_force)  # the sensor reads it at once
    # the deflection follows within wall_tau (10 ms): 1 − e^(−0.1) of it after one tick
    assert w.deflections[-1][0] == pytest.approx(5e-5 * F[0] * (1.0 - np.exp(-0.1)))
    for _ in range(200):
        F = load.apply(w, T, entry, axis, True, p_tip=np.array([0.1e-3, 0.0, 2e-3]))
    assert w.deflections[-1][0] == pytest.approx(5e-5 * F[0], rel=1e-2)  # settled
