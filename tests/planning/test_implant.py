import numpy as np
import pytest

from planning.errors import PlanError
from planning.implant import Implant
from planning.se3 import validate_transform

MM = 1e-3


def test_path_frame():
    imp = Implant.from_axis(36, [0.01, 0.02, 0.03], [0.2, 0.1, -1.0], 10 * MM, 4 * MM)
    T = validate_transform(imp.T_ct_path)
    np.testing.assert_allclose(T[:3, 3], imp.entry)
    np.testing.assert_allclose(T[:3, 2], imp.axis)
    # apex at depth = length on path z
    np.testing.assert_allclose(
        np.linalg.inv(T) @ np.append(imp.apex, 1), [0, 0, 10 * MM, 1], atol=1e-12
    )
    # roll: x_path is the CT x axis projected off the axis
    x = np.array([1.0, 0, 0]) - imp.axis[0] * imp.axis
    np.testing.assert_allclose(T[:3, 0], x / np.linalg.norm(x))
    # along x the fallback is CT y
    along_x = Implant.from_axis(11, [0, 0, 0], [1, 0, 0], 10 * MM, 4 * MM).T_ct_path
    np.testing.assert_allclose(along_x[:3, 0], [0, 1, 0], atol=1e-12)


def test_length_given_in_code_must_match():
    with pytest.raises(
        PlanError,
        match=r"implant 36\.length: got 12 mm, expected \|apex − entry\| "
        r"= 10\.000 mm",
    ):
        Implant(36, [0, 0, 0], [0, 0, -0.01], 4 * MM, length=0.012)
    assert Implant(36, [0, 0, 0], [0, 0, -0.01], 4 * MM, length=0.01).length == pytest.approx(0.01)
