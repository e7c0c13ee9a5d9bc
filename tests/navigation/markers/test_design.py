"""Design checker: known congruences of the grid patterns, facing, symmetry, the rules."""

import json

import numpy as np
import pytest

from navigation.markers.design import (
    DesignCheckConfig,
    best_match,
    check_designs,
    check_to_dict,
    format_check,
)
from navigation.markers.geometry import MarkerGeometry, default_marker, default_markers
from planning import se3
from planning.errors import InputError

CFG = DesignCheckConfig()


@pytest.fixture(scope="module")
def defaults():
    return check_designs(default_markers())


def _report(check, name):
    return next(r for r in check.designs if r.name == name)


def test_defaults_distinct_when_fully_visible(defaults):
    for r in defaults.designs:
        assert r.views[0] == (1, 1)
    for p in defaults.pairs:
        assert p.confusable_views[0] == 0
        assert not np.isfinite(p.full_rms)  # no fit better than 3 mm
        assert p.signature_gap > 0.01


def test_defaults_are_ambiguous_with_hidden_leds(defaults):
    assert defaults.ambiguous
    assert "AMBIGUOUS" in defaults.verdict
    for r in defaults.designs:
        assert r.views[1] == (3, 5)  # two of five 1-hidden views are not identifiable
    for p in defaults.pairs:
        assert p.hidden_rms[0] < 1e-9  # exactly congruent views
        assert "AMBIGUOUS with 1 hidden" in p.verdict


def test_known_congruences(defaults):
    def looks_like(design, hidden):
        return {c.other for c in _report(defaults, design).confusions if c.hidden == hidden}

    # T without a bar end is an L-tetromino: also the L without its top LED...
    assert looks_like("T", (2,)) == {"L", "Seven"}
    assert looks_like("L", (0,)) == {"T", "Seven"}
    # ...the Seven without the end of its bar or of its stem
    assert "T" in looks_like("Seven", (0,)) and "T" in looks_like("Seven", (4,))
    # the L without its foot is four LEDs on a line: no pose at all
    assert (4,) in _report(defaults, "L").degenerate
    # T without both bar ends... is three collinear LEDs
    assert (0, 2) in _report(defaults, "T").degenerate
    # the L's column of 4 leaves its rotation to the foot alone
    assert () in _report(defaults, "L").fragile and () not in _report(defaults, "T").fragile
    assert (1,) not in _report(defaults, "T").fragile  # T without its centre: robust
    assert (0,) in _report(defaults, "T").fragile  # T without a bar end: stem + 1
    # T without a bar end and the stem end: a right isosceles triangle, also the T
    # itself rotated by 90°
    assert "T" in looks_like("T", (0, 4))


def test_mirror_symmetry_and_facing(defaults):
    t, l, s = (_report(defaults, n) for n in ("T", "L", "Seven"))
    assert (t.mirror_poses, t.unresolved_poses) == (1, 0)
    assert (s.mirror_poses, s.unresolved_poses) == (1, 0)
    assert (l.mirror_poses, l.unresolved_poses) == (0, 0)
    assert all(r.planar for r in defaults.designs)
    omni = MarkerGeometry("T", default_marker("T").leds, None)
    r = check_designs([omni]).designs[0]
    assert r.unresolved_poses == 1 and "NOT resolvable" in r.verdict


def test_mirror_image_told_apart_only_by_facing():
    L = default_marker("L")
    J = MarkerGeometry("J", L.leds * [-1.0, 1.0, 1.0], L.normal)
    pair = check_designs([L, J]).pairs[0]
    assert not np.isfinite(pair.full_rms)
    assert pair.full_rms_any < 1e-9
    assert "facing" in pair.verdict
    # without normals the two are the same marker
    Lo, Jo = (MarkerGeometry(m.name, m.leds, None) for m in (L, J))
    assert check_designs([Lo, Jo]).pairs[0].confusable_views[0] == 2


def test_segment_rule():
    t = check_designs([default_marker("T")]).designs[0]
    assert t.min_segment_gap < 1e-9  # the 20 mm segments repeat
    assert t.duplicate_segments > 0 and "5 mm apart" in t.verdict
    unique = MarkerGeometry(
        "U", np.array([[5, 50, 0], [15, 20, 0], [60, 35, 0], [55, 10, 0]]) / 1000.0, None
    )
    u = check_designs([unique]).designs[0]
    assert u.duplicate_segments == 0
    assert u.min_segment_gap >= CFG.segment_gap_m


def test_best_match_known_answer_and_invariance():
    rng = np.random.default_rng(0)
    L = default_marker("L")
    for _ in range(10):
        T = se3.random_transform(rng, max_translation=0.2)
        keep = np.r_[np.sort(rng.permutation(4)[:3]), 4]  # with the foot: not collinear
        src = se3.apply(T, L.leds[keep])
        rms, rms_any, mapping = best_match(src, T[:3, :3] @ L.normal, L.leds, L.normal, CFG)
        assert rms < 1e-9 and rms_any < 1e-9
        assert mapping == tuple(int(i) for i in keep)
        # the same view with the normal reversed matches only ignoring facing
        rms, rms_any, _ = best_match(src, -(T[:3, :3] @ L.normal), L.leds, L.normal, CFG)
        assert not np.isfinite(rms) and rms_any < 1e-9
    # a perturbed copy: RMS of the perturbation
    noisy = L.leds + rng.normal(scale=0.5e-3, size=L.leds.shape)
    rms, _, _ = best_match(noisy, L.normal, L.leds, L.normal, CFG)
    assert 0.1e-3 < rms < 1.0e-3


def test_reports_render(defaults):
    text = format_check(defaults)
    assert "Verdict:" in text and "T / L" in text and "looks like" in text
    data = json.loads(json.dumps(check_to_dict(defaults), allow_nan=False))
    assert data["ambiguous"] is True
    assert [d["name"] for d in data["designs"]] == ["T", "L", "Seven"]
    assert data["designs"][0]["views"][1] == {"hidden": 1, "identifiable": 3, "total": 5}
    assert data["pairs"][0]["full_rms_mm"] is None


def test_bad_input():
    with pytest.raises(InputError, match="at least one marker"):
        check_designs([])
    with pytest.raises(InputError, match="unique marker names"):
        check_designs([default_marker("T"), default_marker("T")])
    with pytest.raises(InputError, match="confusable_rms_m"):
        DesignCheckConfig(confusable_rms_m=5e-3, safe_rms_m=3e-3)
    with pytest.raises(InputError, match="max_hidden"):
        DesignCheckConfig(max_hidden=-1)
