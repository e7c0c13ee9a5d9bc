"""Navigator: raw poses give exactly the Guide's figures; a filter steadies a noisy still
marker by the variance ratio it reports; the uncertainty follows the filter."""

import numpy as np
import pytest

from navigation.guidance.chain import TransformChain
from navigation.guidance.guide import Guide
from navigation.guidance.navigator import (
    CENTROID_BIAS_PX,
    MarkerFilter,
    Navigator,
    UncertaintyInputs,
)
from navigation.markers.geometry import default_marker
from navigation.markers.pose import MarkerPose, MarkerStatus
from navigation.vision.camera import bumblebee2
from planning import se3
from planning.errors import InputError

MARKERS = {"patient": default_marker("L"), "tool": default_marker("T")}
T_CAM_PATIENT = se3.make_transform(se3.from_rotvec([2.8, 0.1, 0.0])[:3, :3], (0.0, 0.02, 0.62))
T_CAM_TOOL = se3.make_transform(se3.from_rotvec([2.9, -0.2, 0.3])[:3, :3], (0.05, -0.03, 0.58))
CHAIN = TransformChain(
    se3.make_transform(None, (0.0, 0.0, 0.01)),
    se3.make_transform(se3.from_rotvec([0.0, 0.3, 0.0])[:3, :3], (0.0, 0.03, 0.0)),
    se3.make_transform(None, (0.0, -0.1, 0.02)),
)
INPUTS = UncertaintyInputs(
    np.array([[0.0, 0.0, 0.0], [0.044, 0.0, 0.0], [0.02, 0.012, 0.0]]), 0.3e-3, np.eye(3) * 1e-8
)


def _noisy(rng, T, name, t, s=0.3e-3, rot=0.01):
    N = se3.from_rotvec(rng.normal(size=3) * rot, rng.normal(size=3) * s)
    return MarkerPose(name, MarkerStatus.OK, N @ T, 0.0, (0, 1, 2, 3, 4), t)


def test_without_filters_it_is_the_guide():
    rng = np.random.default_rng(0)
    nav = Navigator(CHAIN, 0.01, MARKERS, bumblebee2())
    guide = Guide(CHAIN, 0.01)
    for k in range(20):
        p, t = _noisy(rng, T_CAM_PATIENT, "L", k / 48), _noisy(rng, T_CAM_TOOL, "T", k / 48)
        a, b = nav.update(p, t, k / 48 + 0.02), guide.update(p, t, k / 48 + 0.02)
        assert np.array_equal(a.guidance.T_path_tip, b.T_path_tip) and a.uncertainty is None


def test_a_filter_steadies_a_still_marker_as_it_reports():
    rng = np.random.default_rng(1)
    # this test's noise is not the stereo model's: no manoeuvre detection
    quiet = MarkerFilter(maneuver_threshold=0.0)
    nav = Navigator(
        CHAIN, 0.01, MARKERS, bumblebee2(), filters={"patient": quiet}, uncertainty=INPUTS
    )
    raw_tips, shown_tips = [], []
    plain = Guide(CHAIN, 0.01)
    for k in range(400):
        p, t = _noisy(rng, T_CAM_PATIENT, "L", k / 48), _noisy(rng, T_CAM_TOOL, "T", k / 48, 0, 0)
        f = nav.update(p, t, k / 48 + 0.02)
        if k >= 200:
            shown_tips.append(f.guidance.T_path_tip[:3, 3])
            raw_tips.append(plain.update(p, t, k / 48 + 0.02).T_path_tip[:3, 3])
    var_raw = np.var(raw_tips, axis=0).sum()
    var_shown = np.var(shown_tips, axis=0).sum()
    assert var_shown < 0.25 * var_raw  # α = 0.2 on the centroid: ≈ 0.15 (Kalata)
    # with the filter, the patient's predicted share falls below its raw value
    u = f.uncertainty
    raw_u = nav.uncertainty(f.poses, {"patient": p, "tool": t})
    assert np.trace(u.sources["patient"]) == pytest.approx(np.trace(raw_u.sources["patient"]))
    nav_raw = Navigator(CHAIN, 0.01, MARKERS, bumblebee2(), uncertainty=INPUTS)
    unfiltered = nav_raw.update(p, t, 400 / 48).uncertainty
    assert np.trace(u.sources["patient"]) < 0.2 * np.trace(unfiltered.sources["patient"])
    lag_t, lag_r = MarkerFilter().acceleration_lag(1 / 48)
    assert lag_t == pytest.approx((1 / 48) ** 2 * 0.8 / (0.04 / 1.8))
    assert lag_r > lag_t


def test_missing_poses_pass_through_unfiltered():
    nav = Navigator(CHAIN, 0.01, MARKERS, bumblebee2(), filters={"patient": MarkerFilter()})
    f = nav.update(MarkerPose.missing("L", 0.0), MarkerPose.missing("T", 0.0), 0.0)
    assert f.guidance.T_path_tip is None and f.poses["patient"].status is MarkerStatus.MISSING


def test_bad_inputs_raise():
    with pytest.raises(InputError, match="markers"):
        Navigator(CHAIN, 0.01, {"patient": MARKERS["patient"]}, bumblebee2())
    with pytest.raises(InputError, match="filters"):
        Navigator(CHAIN, 0.01, MARKERS, bumblebee2(), filters={"digitizer": MarkerFilter()})
    with pytest.raises(InputError, match="fle_rms"):
        UncertaintyInputs(INPUTS.fiducials_ct, -1.0, np.eye(3))
    with pytest.raises(InputError, match="uncertainty"):
        Navigator(CHAIN, 0.01, MARKERS, bumblebee2()).uncertainty({})
    for bad in (-0.01, 2.0, float("nan")):
        with pytest.raises(InputError, match="centroid_bias_px"):
            UncertaintyInputs(INPUTS.fiducials_ct, 0.3e-3, np.eye(3), centroid_bias_px=bad)


def test_no_filter_averages_the_centroid_bias():
    """The spots' bias is the same in every frame of a still marker: its part of the
    predicted covariance is the same with the filter as without, while the noise's falls."""
    assert INPUTS.centroid_bias_px == CENTROID_BIAS_PX > 0  # carried by default
    no_bias = UncertaintyInputs(
        INPUTS.fiducials_ct, INPUTS.fle_rms, INPUTS.cov_tip, centroid_bias_px=0.0
    )
    quiet = {"patient": MarkerFilter(maneuver_threshold=0.0)}
    navs = {
        (f, b): Navigator(
            CHAIN,
            0.01,
            MARKERS,
            bumblebee2(),
            filters=quiet if f else None,
            uncertainty=INPUTS if b else no_bias,
        )
        for f in (False, True)
        for b in (False, True)
    }
    rng = np.random.default_rng(4)
    for k in range(300):
        p = _noisy(rng, T_CAM_PATIENT, "L", k / 48)
        t = _noisy(rng, T_CAM_TOOL, "T", k / 48, 0, 0)
        got = {
            key: nav.update(p, t, k / 48).uncertainty.sources["patient"]
            for key, nav in navs.items()
        }
    bias_raw = np.trace(got[(False, True)] - got[(False, False)])
    bias_filtered = np.trace(got[(True, True)] - got[(True, False)])
    assert bias_raw > 0.0
    assert bias_filtered == pytest.approx(bias_raw, rel=0.02)
    assert np.trace(got[(True, False)]) < 0.2 * np.trace(got[(False, False)])
