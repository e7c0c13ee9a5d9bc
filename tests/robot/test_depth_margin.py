"""The depth stop's margin from the served depth's σ: known answers, the window, bad input."""

import math

import numpy as np
import pytest

from navigation.guidance.uncertainty import TipUncertainty
from planning.errors import InputError
from robot.depth_margin import DepthMarginConfig, UncertainDepthMargin


def unc(sigma_z, sigma_xy=1e-4):
    cov = np.diag([sigma_xy**2, sigma_xy**2, sigma_z**2])
    return TipUncertainty(cov, {"tool": cov})


def test_the_rule_known_answers():
    c = DepthMarginConfig()
    assert c.z == pytest.approx(2.326348, abs=1e-6)
    assert c.margin(0.0) == 2e-4  # never below the controller's fixed margin
    assert c.margin(1e-4) == 2e-4  # 2.33 σ − 0.2 mm < 0.2 mm
    assert c.margin(3e-4) == pytest.approx(2.326348 * 3e-4 - 2e-4)
    c95 = DepthMarginConfig(confidence=0.95, base_margin=0.0, allowed_overshoot=0.0)
    assert c95.margin(1e-4) == pytest.approx(1.644854e-4, rel=1e-6)


def test_the_overshoot_probability_is_the_confidence():
    """Monte Carlo: served-depth errors of the stated σ, the stop at planned − margin: the
    true depth passes planned + allowed in 1 − confidence of holes."""
    c = DepthMarginConfig(confidence=0.95, base_margin=0.0)
    sigma = 4e-4
    err = np.random.default_rng(7).normal(0.0, sigma, 200_000)  # true − served
    over = -c.margin(sigma) + err  # true depth − planned
    assert np.mean(over > c.allowed_overshoot) == pytest.approx(0.05, abs=0.002)


def test_the_largest_sigma_of_the_last_window_frames():
    m = UncertainDepthMargin(DepthMarginConfig(window=3))
    assert m.margin == 2e-4 and m.sigma_depth == 0.0
    m.update(None)  # no prediction yet: nothing folded
    assert m.frames == 0
    for s in (9e-4, 2e-4, 3e-4, 2.5e-4):  # the first one (still approaching) falls out
        m.update(unc(s))
    assert m.frames == 4
    assert m.sigma_depth == pytest.approx(3e-4)
    assert m.margin == pytest.approx(DepthMarginConfig().margin(3e-4))
    m.reset()
    assert m.sigma_depth == 0.0 and m.frames == 0


@pytest.mark.parametrize(
    "kw, field",
    [
        ({"base_margin": -1e-4}, "base_margin"),
        ({"allowed_overshoot": math.nan}, "allowed_overshoot"),
        ({"confidence": 1.0}, "confidence"),
        ({"confidence": 0.2}, "confidence"),
        ({"window": 0}, "window"),
    ],
)
def test_bad_config(kw, field):
    with pytest.raises(InputError, match=field):
        DepthMarginConfig(**kw)


def test_bad_sigma_and_variance():
    with pytest.raises(InputError, match="sigma_depth"):
        DepthMarginConfig().margin(-1e-4)
    bad = TipUncertainty(np.diag([1e-8, 1e-8, math.nan]), {})
    with pytest.raises(InputError, match=r"cov\[2, 2\]"):
        UncertainDepthMargin().update(bad)
