"""The simulated flange force/torque sensor: the wrench in the sensor frame with the handpiece's
weight, bias and noise, delivered after its latency at its rate."""

import math

import numpy as np
import pytest

from planning.errors import InputError
from planning.se3 import from_rotvec
from robot.sim.ft_sensor import GRAVITY, ForceSensorSpec, SimForceSensor

EXACT = ForceSensorSpec(noise=0.0, cutting_noise=0.0, torque_noise=0.0, bias=0.0, drift=0.0)


def flange():
    T = from_rotvec((math.radians(90.0), 0.0, 0.0))  # the flange's z along base −y
    T[:3, 3] = (0.4, 0.1, 0.3)
    return T


def test_the_reading_is_the_wrench_in_the_sensor_frame_after_its_latency():
    s = SimForceSensor(EXACT)
    T = flange()
    R = T[:3, :3]
    F = np.array([0.0, 15.0, 0.0])  # bone pushing the bur back along the drill (base +y)
    p_tip = T[:3, 3] + R @ np.array([0.0, 0.0, 0.15])
    s.sample(1.0, F, T, p_tip, True)
    assert s.read(1.0) is None  # 1 ms latency
    r = s.read(1.001)
    assert r.t == 1.0
    W = EXACT.tool_mass * GRAVITY
    np.testing.assert_allclose(r.force, R.T @ (F + W), atol=1e-12)
    np.testing.assert_allclose(r.force[2], -15.0, atol=1e-12)  # along the flange's −z
    # the torque: the handpiece's weight over its centre of mass (thrust is along the lever)
    tau_w = np.cross([0.0, 0.0, EXACT.tool_com], R.T @ W)
    np.testing.assert_allclose(r.torque, tau_w, atol=1e-12)


def test_rate_noise_and_bias():
    spec = ForceSensorSpec(rate=500.0, drift=0.0)
    s = SimForceSensor(spec, seed=3)
    T = flange()
    ts = np.arange(0.0, 1.0, 1e-3)
    got = {}
    for t in ts:
        s.sample(float(t), np.zeros(3), T, T[:3, 3], False)
        r = s.read(float(t))
        if r is not None:
            got[r.t] = r.force
    assert len(got) == pytest.approx(500, abs=2)  # one sample per 2 ms
    f = np.array(list(got.values())) - T[:3, :3].T @ (spec.tool_mass * GRAVITY)
    np.testing.assert_allclose(f.mean(axis=0), s.bias, atol=0.1)
    assert np.all(np.abs(s.bias) <= spec.bias)
    np.testing.assert_allclose(f.std(axis=0), spec.noise, rtol=0.15)


def test_a_probe_samples_at_every_read():
    T = flange()
    s = SimForceSensor(EXACT, probe=lambda: (np.zeros(3), T, T[:3, 3], False))
    assert s.read(0.0) is None and s.read(0.001).t == 0.0 and s.read(0.002).t == 0.001


def test_bad_spec_raises():
    with pytest.raises(InputError, match=r"ForceSensorSpec\.rate"):
        ForceSensorSpec(rate=0.5)
    with pytest.raises(InputError, match=r"ForceSensorSpec\.noise"):
        ForceSensorSpec(noise=-1.0)
