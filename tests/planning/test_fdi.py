import pytest

from planning.errors import PlanError
from planning.fdi import all_sites, is_valid, jaw, neighbours, parse_fdi, quadrant


def test_all_32_permanent_sites_parse():
    sites = all_sites()
    assert len(sites) == 32 and len(set(sites)) == 32
    for code in sites:
        s = parse_fdi(code)
        assert s.code == code and parse_fdi(str(code)) == s


@pytest.mark.parametrize(
    ("code", "q", "jaw_", "side", "name"),
    [
        (11, 1, "maxilla", "right", "central incisor"),
        (28, 2, "maxilla", "left", "third molar"),
        (36, 3, "mandible", "left", "first molar"),
        (45, 4, "mandible", "right", "second premolar"),
    ],
)
def test_known_sites(code, q, jaw_, side, name):
    s = parse_fdi(code)
    assert (s.quadrant, s.jaw, s.side, s.name) == (q, jaw_, side, name)
    assert quadrant(code) == q and jaw(code) == jaw_
    assert str(s) == str(code)


def test_label_and_posterior():
    s = parse_fdi(36)
    assert s.label == "36 (lower left first molar)"
    assert s.is_posterior and s.is_mandibular
    assert not parse_fdi(13).is_posterior


@pytest.mark.parametrize("bad", [19, 10, 51, 85, 9, 100, 0, -36, "3-6", "x6", True, 36.5, None])
def test_invalid_sites_rejected(bad):
    with pytest.raises(PlanError, match=r"site: got .*expected a permanent-tooth FDI code"):
        parse_fdi(bad)
    assert not is_valid(bad)


def test_field_name_in_message():
    with pytest.raises(PlanError, match=r"implants\[2\]\.site: got 19"):
        parse_fdi(19, "implants[2].site")


def test_neighbours_cross_midline():
    assert neighbours(36) == (35, 37)
    assert neighbours(11) == (12, 21)
    assert neighbours(41) == (31, 42)
    assert neighbours(18) == (17,)
