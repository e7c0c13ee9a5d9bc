"""The ideal world's one remaining systematic error, the spot centroids' bias (pixel-locking):
the stated figure covers the renderer's, and the registration's prediction carries it.

Issue 13: the ideal freehand world (no error source) showed a constant display error of
0.2–0.3 mm per trial that no covariance term modelled.  Swapping eq. 1's factors for their
truth traced it to the registration: the patient marker, face-on, is tilted ~0.15° by its
spots' bias while the jaw holds still during the digitizing, and every fiducial is measured
through that same tilt, which the fit carries whole to the site ~80 mm away.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from navigation.guidance.navigator import CENTROID_BIAS_PX
from navigation.guidance.uncertainty import CHI2_95, registration_covariance
from navigation.sim.calibration import calibrate
from navigation.sim.campaign import CAMPAIGN_PHANTOM, configured, perturbed_implant, trial_seed
from navigation.sim.centroid_bias import centroid_bias
from navigation.sim.error_model import ErrorModel
from navigation.sim.freehand import FreehandConfig
from navigation.sim.hand import HandConfig
from navigation.sim.patient_motion import PatientMotion
from navigation.sim.world import SimWorld
from planning import se3
from planning.errors import InputError
from planning.phantom import make_phantom


def test_the_stated_bias_covers_the_renderers_pixel_locking():
    got = centroid_bias(seed=0, frames=12)
    assert got["spots"] >= 300
    for s in got["sigma_px"]:  # stated a little above the measured, not far above
        assert 0.5 * CENTROID_BIAS_PX <= s <= CENTROID_BIAS_PX
    # an error per sub-pixel position, not a shift of every spot
    assert max(abs(m) for m in got["mean_px"]) < 0.2 * CENTROID_BIAS_PX
    assert got["max_px"] < 5.0 * CENTROID_BIAS_PX


def test_bad_measurement_settings_raise():
    with pytest.raises(InputError, match="frames"):
        centroid_bias(frames=1)
    with pytest.raises(InputError, match="shift"):
        centroid_bias(shift=0.05)


def _ideal_world(trial: int, phantom) -> tuple[SimWorld, int]:
    """The ideal campaign world of ``dentnav campaign --mode freehand --seed 1 --errors
    ideal``'s trial ``trial`` (the jaw's typical motion, the perturbed plan)."""
    s = trial_seed(1, trial)
    world = SimWorld.default(
        s, PatientMotion.typical(s, duration=20.0), phantom=phantom, errors=ErrorModel.ideal()
    )
    return world.with_plan(perturbed_implant(phantom.plan, np.random.default_rng(s))), s


def _d2(world: SimWorld, s: int, bias: float) -> float:
    """Mahalanobis² of the TRUE registration error at the planned entry under the predicted
    covariance, for the session's own calibration draws (``run_session``'s stream)."""
    cfg = configured(FreehandConfig(), ErrorModel.ideal()).calibration
    rng = np.random.default_rng([s, 0xF4EE])
    HandConfig.randomized(rng)
    cal = calibrate(world, rng, replace(cfg, centroid_bias_spec=bias))
    entry = world.implant.entry
    e = se3.apply(cal.T_ct_patient, se3.apply(se3.invert(world.T_ct_patient), entry)) - entry
    cov = registration_covariance(
        cal.registration.points_ct, entry, cal.fiducial_fle, cal.fiducial_common_ct
    )
    return float(e @ np.linalg.solve(cov, e))


@pytest.fixture(scope="module")
def phantom():
    return make_phantom(CAMPAIGN_PHANTOM)


def test_the_ideal_worlds_registration_error_is_predicted(phantom):
    """Known answer: the ideal world's registration error (0.25–0.3 mm at the entry in trials
    0 and 1, from the patient marker's frozen tilt) lies inside the predicted 95 % ellipsoid;
    without the centroid-bias term the prediction (0.09 mm RMS) missed it (d² ≈ 26)."""
    for trial in (0, 1):
        world, s = _ideal_world(trial, phantom)
        assert _d2(world, s, CENTROID_BIAS_PX) <= CHI2_95[3]
    world, s = _ideal_world(0, phantom)
    assert _d2(world, s, 0.0) > 2.0 * CHI2_95[3]
