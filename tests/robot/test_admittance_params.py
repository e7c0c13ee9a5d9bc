"""robot.admittance_params: the lateral admittance's parameters, their checks and the
stated wall stiffness."""

import pytest

from planning.errors import InputError
from robot.admittance_params import AdmittanceParams


@pytest.mark.parametrize(
    "field,value",
    [("deadband", -1.0), ("damping", 0.0), ("max_speed", float("nan")), ("max_accel", True),
     ("release_speed", float("inf")), ("surface_margin", "1"), ("baseline_time", -0.2)],
)  # fmt: skip
def test_bad_parameters_are_refused(field, value):
    with pytest.raises(InputError, match=rf"AdmittanceParams\.{field}"):
        AdmittanceParams(**{field: value})


def test_confirm_offset_must_be_below_the_bound():
    with pytest.raises(InputError, match="confirm_offset"):
        AdmittanceParams(max_offset=1e-3, confirm_offset=1e-3)


def test_escape_offset_must_be_below_the_bound():
    with pytest.raises(InputError, match=r"AdmittanceParams\.escape_offset"):
        AdmittanceParams(max_offset=1e-3, escape_offset=2e-3)


def test_the_stated_wall_stiffness_in_series_with_the_bur():
    """56 N/mm² × 1.5 mm = 84 N/mm in series with 140 N/mm: 52.5 N/mm; with no depth the
    stated 1.5 mm; never below full_engagement (0.8 mm: 44.8 ∥ 140 = 33.94 N/mm)."""
    p = AdmittanceParams()
    assert p.stated_stiffness(1.5e-3) == pytest.approx(52.5e3)
    assert p.stated_stiffness(None) == pytest.approx(52.5e3)
    assert p.stated_stiffness(0.2e-3) == pytest.approx(44.8e3 * 140e3 / 184.8e3)


@pytest.mark.parametrize(
    "field,value,match",
    [("correction_ratio", 1.6, r"AdmittanceParams\.correction_ratio"),
     ("loop_delay", 0.0, r"AdmittanceParams\.loop_delay"),
     ("wall_stiffness", float("nan"), r"AdmittanceParams\.wall_stiffness"),
     ("observer", 1, r"AdmittanceParams\.observer"),
     ("release_force", -1.0, r"AdmittanceParams\.release_force")],
)  # fmt: skip
def test_bad_observer_parameters_are_refused(field, value, match):
    with pytest.raises(InputError, match=match):
        AdmittanceParams(**{field: value})
