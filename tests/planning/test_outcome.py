"""Hole deviations from a tip path: known answers, invariance, the depth stop, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planning.ct import CTVolume
from planning.errors import GeometryError, InputError, ShapeError, UnitsError
from planning.outcome import HoleDeviation, measure_hole, summarize
from planning.phantom import make_phantom
from planning.plan import Implant
from planning.se3 import apply, random_transform

MM = 1e-3


@pytest.fixture(scope="module")
def phantom():
    return make_phantom()


@pytest.fixture(scope="module")
def implant(phantom):
    return phantom.plan.implant()


def _perp(a):
    u = np.cross(a, [0.0, 1.0, 0.0])
    return u / np.linalg.norm(u)


def _line(p0, d, s0, s1, n=4000):
    s = np.linspace(s0, s1, n)
    return p0 + s[:, None] * d


def test_straight_path_along_the_plan_has_zero_deviation(implant):
    D = implant.drill_depth
    dev = measure_hole(_line(implant.entry, implant.axis, -5 * MM, D), implant)
    assert dev.entry == pytest.approx(0.0, abs=1e-12)
    assert dev.apex == pytest.approx(0.0, abs=1e-12)
    assert dev.angle == pytest.approx(0.0, abs=1e-9)
    assert dev.depth == pytest.approx(0.0, abs=1e-12)
    assert not dev.depth_stop_violation
    assert dev.achieved_depth == pytest.approx(D)


def test_straight_path_with_the_ct_finds_the_bone_surface(phantom, implant):
    dev = measure_hole(
        _line(implant.entry, implant.axis, -5 * MM, implant.drill_depth), implant, phantom.volume
    )
    # the crest is voxelised at 0.5 mm: the 50 % edge lies within a fifth of a voxel
    assert dev.entry < 0.15 * MM
    assert dev.lateral_entry < 1e-9
    assert dev.angle < math.radians(0.01)
    assert abs(dev.depth) < 1e-12 and dev.apex < 1e-12


def test_a_fixed_threshold_alone_would_sit_outside_the_cortex(phantom, implant):
    """The refinement matters: the first sample ≥ 300 HU is ~0.4 mm before the surface."""
    path = _line(implant.entry, implant.axis, -5 * MM, implant.drill_depth)
    hu = phantom.volume.sample(path)
    first = path[int(np.argmax(hu >= 300.0))]
    assert (first - implant.entry) @ implant.axis < -0.2 * MM


def test_known_offset_tilt_and_depth(implant):
    """Entry moved 0.5 mm sideways, axis tilted 2° and drilled 0.3 mm too deep."""
    a, e, D = implant.axis, implant.entry, implant.drill_depth
    u = _perp(a)
    delta, theta, extra = 0.5 * MM, math.radians(2.0), 0.3 * MM
    a2 = math.cos(theta) * a + math.sin(theta) * u
    L = (D + extra) / math.cos(theta)
    dev = measure_hole(_line(e + delta * u, a2, -5 * MM, L), implant)
    assert dev.entry == pytest.approx(delta, abs=1e-9)
    assert dev.lateral_entry == pytest.approx(delta, abs=1e-9)
    assert dev.angle == pytest.approx(theta, abs=1e-9)
    assert dev.depth == pytest.approx(extra, abs=1e-9)
    lateral_apex = delta + L * math.sin(theta)
    assert dev.lateral_apex == pytest.approx(lateral_apex, abs=1e-9)
    assert dev.apex == pytest.approx(math.hypot(lateral_apex, extra), abs=1e-9)
    assert dev.depth_stop_violation
    np.testing.assert_allclose(dev.entry_point, e + delta * u, atol=1e-9)


def test_shift_along_the_ridge_with_the_ct(phantom, implant):
    shift = np.array([0.0, 1.0 * MM, 0.0])
    path = _line(implant.entry + shift, implant.axis, -5 * MM, implant.drill_depth)
    dev = measure_hole(path, implant, phantom.volume)
    assert dev.lateral_entry == pytest.approx(1.0 * MM, abs=1e-6)
    assert dev.entry == pytest.approx(1.0 * MM, abs=0.05 * MM)
    assert dev.apex == pytest.approx(1.0 * MM, abs=1e-9)
    assert dev.angle < math.radians(0.01)


@pytest.mark.parametrize(
    ("extra_mm", "violation"), [(0.0, False), (0.14, False), (0.19, False), (0.21, True)]
)
def test_depth_stop_violation_is_beyond_plan_plus_0_2_mm(implant, extra_mm, violation):
    D = implant.drill_depth
    dev = measure_hole(_line(implant.entry, implant.axis, -2 * MM, D + extra_mm * MM), implant)
    assert dev.depth == pytest.approx(extra_mm * MM, abs=1e-9)
    assert dev.depth_stop_violation is violation


def test_shallow_poke_before_drilling_is_not_the_entry(phantom, implant):
    """A hovering tip that dips 0.3 mm into the bone 1.5 mm away, comes out and then drills
    on the plan: the hole's entry is where the drilling went in."""
    a, e = implant.axis, implant.entry
    u = _perp(a)
    off = e + 1.5 * MM * u
    poke = np.concatenate(
        [_line(off, a, -3 * MM, 0.3 * MM, 300), _line(off, a, 0.3 * MM, -3 * MM, 300)]
    )
    hop = _line(off - 3 * MM * a, (e - off) / np.linalg.norm(e - off), 0.0, 1.5 * MM, 100)
    drill = _line(e, a, -3 * MM, implant.drill_depth, 3000)
    path = np.concatenate([poke, hop, drill])
    for volume in (None, phantom.volume):
        dev = measure_hole(path, implant, volume)
        assert dev.lateral_entry < 0.01 * MM
        assert dev.angle < math.radians(0.05)


def _block(gap_slices):
    """A 20 mm cube of bone (1500 HU) below z = 9.75 mm (the 50 % edge between the voxel
    centres 9.5 and 10 mm) with soft-tissue layers (40 HU) at the given k slices."""
    hu = np.full((40, 40, 40), -1000.0, dtype=np.float32)
    hu[:20] = 1500.0
    for k in gap_slices:
        hu[k] = 40.0
    return CTVolume.from_array(hu, (0.5 * MM,) * 3)


@pytest.mark.parametrize(("gap", "entry_mm"), [((), 0.0), ((14,), 0.0), (range(12, 18), 4.0)])
def test_noise_dips_are_not_exits_but_real_gaps_are(gap, entry_mm):
    imp = Implant.from_axis(36, (10 * MM, 10 * MM, 9.75 * MM), (0, 0, -1), 8 * MM, 4 * MM)
    path = _line(imp.entry, imp.axis, -3 * MM, 8 * MM)
    dev = measure_hole(path, imp, _block(gap))
    assert dev.entry == pytest.approx(entry_mm * MM, abs=0.02 * MM)
    assert dev.depth == pytest.approx(0.0, abs=1e-9)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_deviations_are_invariant_under_a_rigid_motion(seed):
    rng = np.random.default_rng(seed)
    entry, axis = np.array([0.04, -0.015, -0.05]), np.array([0.1, 0.05, -1.0])
    imp = Implant.from_axis(36, entry, axis, 10 * MM, 4.1 * MM, 10.5 * MM)
    path = _line(imp.entry + rng.normal(0, 0.3 * MM, 3), imp.axis + rng.normal(0, 0.03, 3),
                 -4 * MM, 10.5 * MM + rng.normal(0, 0.5 * MM))  # fmt: skip
    T = random_transform(rng, math.pi, 0.1)
    moved = Implant(36, apply(T, imp.entry), apply(T, imp.apex), imp.diameter, imp.drill_depth)
    d1, d2 = measure_hole(path, imp), measure_hole(apply(T, path), moved)
    for name in ("entry", "apex", "angle", "depth", "lateral_entry", "lateral_apex"):
        assert getattr(d1, name) == pytest.approx(getattr(d2, name), abs=1e-9)


def test_summarize_known_values(implant):
    def dev(entry_mm, depth_mm, violation=False):
        z = np.zeros(3)
        return HoleDeviation(entry_mm * MM, 2 * entry_mm * MM, math.radians(entry_mm),
                             depth_mm * MM, 0.0, 0.0, violation, z, z, 0.0, 0.0)  # fmt: skip

    out = summarize([dev(1, -0.5), dev(2, 0.5, True), dev(3, 1.5, True)])
    assert out["trials"] == 3 and out["depth_stop_violations"] == 2
    assert out["depth_signed_mm_max"] == pytest.approx(1.5)
    assert out["depth_signed_mm_mean"] == pytest.approx(0.5)
    assert out["entry_mm_mean"] == pytest.approx(2.0)
    assert out["entry_mm_sd"] == pytest.approx(1.0)
    assert out["entry_mm_p95"] == pytest.approx(2.9)
    assert out["entry_mm_max"] == pytest.approx(3.0)
    assert out["apex_mm_mean"] == pytest.approx(4.0)
    assert out["angle_deg_max"] == pytest.approx(3.0)
    assert out["depth_mm_mean"] == pytest.approx((0.5 + 0.5 + 1.5) / 3)  # of |depth|
    assert out["depth_signed_mm_mean"] == pytest.approx(0.5)
    one = summarize([dev(1, 0.2)])
    assert one["entry_mm_sd"] == 0.0 and one["trials"] == 1


def test_summarize_rejects_empty_and_foreign_items():
    with pytest.raises(InputError, match="deviations: got empty"):
        summarize([])
    with pytest.raises(InputError, match=r"deviations\[0\].*HoleDeviation"):
        summarize([{"entry": 1.0}])


def test_bad_paths_are_refused(phantom, implant):
    a, e, D = implant.axis, implant.entry, implant.drill_depth
    with pytest.raises(ShapeError, match=r"tip_path_ct: got shape \(5, 2\)"):
        measure_hole(np.zeros((5, 2)), implant)
    with pytest.raises(ShapeError, match=r"N ≥ 2"):
        measure_hole(np.zeros((1, 3)), implant)
    path = _line(e, a, -2 * MM, D)
    path[7, 1] = np.nan
    with pytest.raises(ShapeError, match=r"tip_path_ct\[7\].*finite"):
        measure_hole(path, implant)
    with pytest.raises(UnitsError, match="millimetres"):
        measure_hole(_line(e, a, -2 * MM, D) * 1000.0, implant)
    with pytest.raises(GeometryError, match=r"deepest -1\.000 mm, expected .* crosses it"):
        measure_hole(_line(e, a, -5 * MM, -1 * MM), implant)
    with pytest.raises(GeometryError, match=r"depth 1\.000 mm at the start"):
        measure_hole(_line(e, a, 1 * MM, D), implant)
    with pytest.raises(GeometryError, match="enters bone"):
        measure_hole(_line(e, a, -9 * MM, -3 * MM), implant, phantom.volume)
    with pytest.raises(GeometryError, match="starts inside bone"):
        measure_hole(_line(e, a, 1 * MM, D), implant, phantom.volume)
    with pytest.raises(InputError, match="implant: got dict"):
        measure_hole(_line(e, a, -2 * MM, D), {"entry": e})
    with pytest.raises(InputError, match="volume: got ndarray"):
        measure_hole(_line(e, a, -2 * MM, D), implant, np.zeros((3, 3, 3)))
    with pytest.raises(InputError, match="bone_hu"):
        measure_hole(_line(e, a, -2 * MM, D), implant, bone_hu=float("nan"))
