"""The jaw's simulated motion: each case's known answer, superposition, the standard
patient's flat parameters, determinism, bad input."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from navigation.patient_motion import (
    Breathing,
    CompositeMotion,
    Drift,
    JawMotion,
    Jerk,
    PatientMotion,
    StaticJaw,
    Wander,
)
from planning.errors import InputError, ShapeError, UnitsError
from planning.se3 import apply, from_rotvec, rotation_angle, validate_transform

TIMES = np.linspace(0.0, 20.0, 41)


def test_still_is_the_identity():
    m = PatientMotion.still()
    assert m.is_still
    for t in TIMES:
        np.testing.assert_array_equal(m.T_world_jaw(t), np.eye(4))


def test_drift_is_linear_in_time():
    v = np.array([2e-5, -1e-5, 3e-5])
    m = PatientMotion(drift_velocity=v)
    assert not m.is_still
    for t in TIMES:
        T = m.T_world_jaw(t)
        np.testing.assert_allclose(T[:3, 3], v * t, atol=1e-15)
        np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-15)


def test_rotation_drift_turns_about_the_centre():
    c = np.array([0.03, -0.02, -0.06])
    w = np.array([0.0, 0.0, math.radians(0.05)])
    m = PatientMotion(rotation_drift=w, center=c)
    for t in (1.0, 7.5, 20.0):
        T = validate_transform(m.T_world_jaw(t))
        np.testing.assert_allclose(apply(T, c), c, atol=1e-15)  # the centre stays put
        assert rotation_angle(T) == pytest.approx(math.radians(0.05) * t, rel=1e-9)


def test_breathing_is_periodic_with_its_amplitude():
    amp = np.array([0.0, 1e-4, 2e-4])
    m = PatientMotion(breathing_amplitude=amp, breathing_frequency=0.25, breathing_phase=0.3)
    for t in (0.0, 1.3, 5.7):
        np.testing.assert_allclose(m.T_world_jaw(t), m.T_world_jaw(t + 4.0), atol=1e-15)
    ts = np.linspace(0.0, 4.0, 4001)
    peak = max(np.linalg.norm(m.T_world_jaw(t)[:3, 3]) for t in ts)
    assert peak == pytest.approx(np.linalg.norm(amp), rel=1e-5)
    # a scalar amplitude means along z
    np.testing.assert_array_equal(PatientMotion(breathing_amplitude=1e-4).breathing_amplitude,
                                  [0.0, 0.0, 1e-4])  # fmt: skip


def test_jerk_ramps_in_over_its_duration():
    d = np.array([1e-3, 0.0, -5e-4])
    m = PatientMotion(jerk_time=3.0, jerk_displacement=d, jerk_duration=0.2)
    np.testing.assert_array_equal(m.T_world_jaw(2.999)[:3, 3], 0.0)
    np.testing.assert_allclose(m.T_world_jaw(3.1)[:3, 3], d / 2, atol=1e-15)
    np.testing.assert_allclose(m.T_world_jaw(3.2)[:3, 3], d, atol=1e-15)
    np.testing.assert_allclose(m.T_world_jaw(30.0)[:3, 3], d, atol=1e-15)
    ramp = [float(np.linalg.norm(m.T_world_jaw(t)[:3, 3])) for t in np.linspace(3.0, 3.2, 21)]
    assert all(b >= a for a, b in itertools.pairwise(ramp))


def test_wander_is_smooth_seeded_and_has_its_rms():
    m = PatientMotion(wander=1e-4, seed=7)
    ts = np.linspace(0.0, 2000.0, 40001)
    p = np.array([m.T_world_jaw(t)[:3, 3] for t in ts])
    rms = math.sqrt(float(np.mean(np.sum(p**2, axis=1))))
    assert rms == pytest.approx(1e-4, rel=0.1)
    step = np.linalg.norm(np.diff(p, axis=0), axis=1).max()  # 50 ms apart: smooth
    assert step < 0.2 * 1e-4
    again = PatientMotion(wander=1e-4, seed=7)
    other = PatientMotion(wander=1e-4, seed=8)
    np.testing.assert_array_equal(again.T_world_jaw(12.3), m.T_world_jaw(12.3))
    assert not np.allclose(other.T_world_jaw(12.3), m.T_world_jaw(12.3))


def test_typical_motion_is_seeded_and_plausible():
    a, b = PatientMotion.typical(3), PatientMotion.typical(3)
    np.testing.assert_array_equal(a.T_world_jaw(9.0), b.T_world_jaw(9.0))
    assert not np.allclose(PatientMotion.typical(4).T_world_jaw(9.0), a.T_world_jaw(9.0))
    for seed in range(5):
        m = PatientMotion.typical(seed, jerk=True, duration=15.0)
        assert m.jerk_time is not None and 3.0 <= m.jerk_time <= 12.0
        for t in np.linspace(0.0, 15.0, 31):
            T = validate_transform(m.T_world_jaw(t))
            assert np.linalg.norm(T[:3, 3]) < 3e-3  # a few mm at most over a session
            assert rotation_angle(T) < math.radians(0.5)
    assert PatientMotion.typical(0, drift=False, breathing=False, wander=False).is_still


def test_bad_values_are_refused():
    with pytest.raises(UnitsError, match=r"drift_velocity: .*≤ 0.01 m/s"):
        PatientMotion(drift_velocity=(0.05, 0.0, 0.0))  # 5 cm/s: not a drifting jaw
    with pytest.raises(ShapeError, match="breathing_amplitude: got shape"):
        PatientMotion(breathing_amplitude=(1e-4, 0.0))
    with pytest.raises(InputError, match="breathing_frequency"):
        PatientMotion(breathing_frequency=0.0)
    with pytest.raises(InputError, match="jerk_duration"):
        PatientMotion(jerk_time=1.0, jerk_duration=0.0)
    with pytest.raises(InputError, match="rotation_drift: got"):
        PatientMotion(rotation_drift=(float("nan"), 0.0, 0.0))
    with pytest.raises(InputError, match="wander"):
        PatientMotion(wander=-1e-4)
    with pytest.raises(InputError, match="seed"):
        PatientMotion(seed=1.5)
    with pytest.raises(InputError, match="t: got nan"):
        PatientMotion.still().T_world_jaw(float("nan"))


# --- the cases ---------------------------------------------------------------------------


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
