"""The jaw-motion cases (navigation.sim.jaw_motion): each case's known answer, superposition,
a rotation about the centre then a translation, bad parts."""

from __future__ import annotations

import numpy as np
import pytest

from navigation.sim.jaw_motion import (
    Breathing,
    CompositeMotion,
    Drift,
    JawMotion,
    Jerk,
    StaticJaw,
    Wander,
)
from navigation.sim.patient_motion import PatientMotion
from planning.errors import InputError, UnitsError
from planning.se3 import apply, from_rotvec, rotation_angle

TIMES = np.linspace(0.0, 20.0, 41)


def test_static_jaw_is_the_identity():
    m = StaticJaw()
    assert m.is_still and not m.rotates
    for t in TIMES:
        np.testing.assert_array_equal(m.T_world_jaw(t), np.eye(4))
    with pytest.raises(InputError, match="t: got nan"):
        m.T_world_jaw(float("nan"))


def test_drift_from_its_start_time():
    d = Drift(velocity=(1e-4, 0, 0), angular_velocity=(0, 0, 1e-3), t_start=1.0)
    np.testing.assert_array_equal(d.T_world_jaw(0.5), np.eye(4))  # at rest before t_start
    np.testing.assert_allclose(d.T_world_jaw(3.0)[:3, 3], (2e-4, 0, 0), atol=1e-15)
    assert rotation_angle(d.T_world_jaw(3.0)) == pytest.approx(2e-3, rel=1e-9)
    np.testing.assert_array_equal(Drift().T_world_jaw(-1.0), np.eye(4))  # from t = 0 by default
    free = Drift((1e-4, 0, 0), t_start=None)  # drifting at any t, at rest at t = 0
    np.testing.assert_allclose(free.T_world_jaw(-2.0)[:3, 3], (-2e-4, 0, 0), atol=1e-15)
    assert Drift((0, 0, 0)).is_still and not free.rotates and d.rotates


def test_breathing_case():
    b = Breathing(amplitude=(0, 0, 3e-4), frequency=0.25)
    assert b.T_world_jaw(1.0)[2, 3] == pytest.approx(3e-4)
    np.testing.assert_allclose(b.T_world_jaw(4.0), np.eye(4), atol=1e-12)
    nod = Breathing((0, 0, 0), angle_amplitude=(1e-3, 0, 0), frequency=0.5, center=(0, 0, -0.05))
    T = nod.T_world_jaw(0.5)
    assert rotation_angle(T) == pytest.approx(1e-3, rel=1e-9)
    np.testing.assert_allclose(apply(T, (0, 0, -0.05)), (0, 0, -0.05), atol=1e-15)
    with pytest.raises(InputError, match=r"Breathing\.frequency"):
        Breathing(frequency=0.0)
    with pytest.raises(UnitsError, match=r"Breathing\.amplitude"):
        Breathing(amplitude=(0, 0, 0.3))  # 30 cm: given in mm?


def test_jerk_case():
    j = Jerk(t0=1.0, displacement=(0, 1e-3, 0), duration=0.05)
    assert j.T_world_jaw(0.99)[1, 3] == 0.0
    assert j.T_world_jaw(1.025)[1, 3] == pytest.approx(5e-4)
    assert j.T_world_jaw(2.0)[1, 3] == pytest.approx(1e-3)
    assert j.ramp(1.0) == 0.0 and j.ramp(1.05) == 1.0
    with pytest.raises(InputError, match=r"Jerk\.duration"):
        Jerk(1.0, duration=0.0)
    with pytest.raises(InputError, match=r"Jerk\.t0"):
        Jerk(float("nan"))


def test_a_case_is_a_rotation_about_its_centre_then_a_translation():
    """T_world_jaw against planning.se3.from_rotvec (about the origin) and about a centre."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        r = rng.normal(size=3)
        r *= rng.uniform(0.0, 0.3) / np.linalg.norm(r)
        p = rng.normal(size=3) * 0.01
        c = rng.normal(size=3) * 0.05
        T = Jerk(0.0, p, r, duration=0.1).T_world_jaw(1.0)  # the move completed
        np.testing.assert_allclose(T, from_rotvec(r, p), atol=1e-12)
        Tc = Jerk(0.0, p, r, duration=0.1, center=c).T_world_jaw(1.0)
        np.testing.assert_allclose(apply(Tc, c), c + p, atol=1e-12)


def test_wander_case_matches_the_patients():
    w = Wander(rms=1e-4, seed=7)
    assert not w.rotates and Wander(rms=0.0).is_still
    m = PatientMotion(wander=1e-4, seed=7)
    np.testing.assert_array_equal(w.T_world_jaw(12.3), m.T_world_jaw(12.3))
    with pytest.raises(InputError, match=r"Wander\.seed"):
        Wander(seed=1.5)


def test_composite_superposes_its_parts():
    d = Drift(velocity=(1e-4, 0, 0), angular_velocity=(0, 0, 1e-3), t_start=1.0)
    j = Jerk(t0=1.0, displacement=(0, 1e-3, 0), duration=0.05)
    c = CompositeMotion(d, j)
    for t in (0.5, 1.02, 3.0):
        np.testing.assert_allclose(c.rotation(t), d.rotation(t) + j.rotation(t), atol=0)
        np.testing.assert_allclose(c.translation(t), d.translation(t) + j.translation(t), atol=0)
        np.testing.assert_allclose(c.T_world_jaw(t), CompositeMotion(j, d).T_world_jaw(t))
    np.testing.assert_allclose(c.T_world_jaw(3.0)[:3, 3], (2e-4, 1e-3, 0), atol=1e-15)
    assert not c.is_still and c.rotates
    assert CompositeMotion().is_still and CompositeMotion(StaticJaw(), Wander(0.0)).is_still
    np.testing.assert_array_equal(CompositeMotion().T_world_jaw(2.0), np.eye(4))
    # the standard patient is the superposition of its parts, exactly
    m = PatientMotion.typical(5, jerk=True, center=(-0.07, 0.0, 0.03))
    assert [type(p) for p in m.parts] == [Drift, Breathing, Wander, Jerk]
    for t in (0.0, 4.2, 11.7):
        np.testing.assert_array_equal(m.T_world_jaw(t), CompositeMotion(*m.parts).T_world_jaw(t))


def test_composite_refuses_bad_parts():
    with pytest.raises(InputError, match=r"motions\[1\]"):
        CompositeMotion(StaticJaw(), "breathing")
    a = Drift(angular_velocity=(0, 0, 1e-3), center=(0, 0, -0.05))
    b = Breathing(angle_amplitude=(1e-3, 0, 0), center=(0, 0, 0))
    with pytest.raises(InputError, match="center"):
        CompositeMotion(a, b)
    # a part that does not rotate has no say about the centre
    c = CompositeMotion(a, Breathing((0, 1e-4, 0)), Wander(1e-5))
    np.testing.assert_array_equal(c.center, (0, 0, -0.05))


def test_every_case_is_a_jaw_motion():
    cases = (StaticJaw(), Drift(), Breathing(), Wander(), Jerk(1.0), CompositeMotion(),
             PatientMotion.still())  # fmt: skip
    assert all(isinstance(m, JawMotion) for m in cases)
