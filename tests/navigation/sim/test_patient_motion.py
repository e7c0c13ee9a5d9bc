"""The standard patient's motion (navigation.sim.patient_motion): flat parameters, each part's
known answer, determinism, bad input."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from navigation.sim.patient_motion import (
    PatientMotion,
)
from planning.errors import InputError, ShapeError, UnitsError
from planning.se3 import apply, rotation_angle, validate_transform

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
