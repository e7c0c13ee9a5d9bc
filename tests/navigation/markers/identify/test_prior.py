"""Continuity (navigation.markers.identify.prior): prior validation, motion bounds, consistency."""

import numpy as np
import pytest

from navigation.markers.geometry import default_markers
from navigation.markers.identify.config import IdentifyConfig
from navigation.markers.identify.prior import PosePrior, check_priors, consistent, prior_arrays
from planning import se3
from planning.errors import InputError

CFG = IdentifyConfig()
T0 = se3.make_transform(np.eye(3), (0.0, 0.0, 0.5))


def _rz(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_check_priors_maps_names_to_indices():
    markers = default_markers()
    p = PosePrior(T0, 0.1)
    out = check_priors(markers, {markers[2].name: p, "unknown": p})
    assert out == {2: p}
    assert check_priors(markers, None) == {}
    with pytest.raises(InputError, match="age"):
        check_priors(markers, {markers[0].name: PosePrior(T0, float("nan"))})


def test_motion_bounds_grow_with_age():
    pri = prior_arrays({0: PosePrior(T0, 0.0), 2: PosePrior(T0, 10.0)}, 3, CFG)
    np.testing.assert_array_equal(pri.valid, [True, False, True])
    assert pri.max_dt[0] == pytest.approx(CFG.prior_translation_m)
    assert pri.min_cos[0] == pytest.approx(np.cos(CFG.prior_rotation_rad))
    assert pri.max_dt[2] == pytest.approx(CFG.prior_translation_m + 10.0 * CFG.prior_speed_m_s)
    assert pri.min_cos[2] == pytest.approx(-1.0)  # capped at a half turn


def test_consistent_within_the_bounds_only():
    pri = prior_arrays({0: PosePrior(T0, 0.0)}, 2, CFG)  # 5 mm, 5°
    t0 = T0[:3, 3]
    hj = np.array([0, 0, 0, 0, 1])
    R = np.stack([np.eye(3), _rz(4.0), _rz(6.0), np.eye(3), np.eye(3)])
    dx, dy = np.array([0.004, 0.0, 0.0]), np.array([0.0, 0.006, 0.0])
    t = np.stack([t0 + dx, t0, t0, t0 + dy, t0])
    np.testing.assert_array_equal(consistent(pri, hj, R, t), [True, True, False, False, False])
