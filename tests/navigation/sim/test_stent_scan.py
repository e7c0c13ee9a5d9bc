"""The stent as scanned and seated: CT-localised fiducials and reseating (navigation.sim.stent_scan)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from navigation.sim.calibration import calibrate
from navigation.sim.error_model import ErrorModel
from navigation.sim.stent_scan import reseat_pose, scan_stent
from navigation.sim.world import SimWorld
from planning import se3
from planning.errors import InputError
from planning.phantom import PhantomSpec, default_plan, make_phantom

MM = 1e-3
SPREAD = default_plan(PhantomSpec(stent="spread", n_fiducials=4))


def test_ideal_keeps_the_true_beads():
    s = scan_stent(SPREAD.fiducials, ErrorModel.ideal(), 1)
    assert s.localisation is None and s.fle_rms == 0.0
    np.testing.assert_array_equal(s.T_ct_stent, np.eye(4))
    for n, p in SPREAD.fiducials.items():
        np.testing.assert_array_equal(s.localised_ct[n], p)
        np.testing.assert_array_equal(s.at_surgery[n], p)


def test_segmented_beads_are_close_and_their_fle_is_estimated():
    model = dataclasses.replace(ErrorModel(), stent_reseat_mm=0.0, stent_reseat_deg=0.0)
    errs, fles = [], []
    for seed in range(3):
        s = scan_stent(SPREAD.fiducials, model, [seed, 7])
        assert list(s.localised_ct) == list(SPREAD.fiducials)
        errs += list(s.localisation_errors().values())
        fles += list(s.fle.values())
    errs = np.array(errs)
    # 0.3 mm voxels, 60 HU noise, ±300 HU streaks: a small fraction of a voxel, never exact
    assert 0.0 < errs.min() and errs.max() < 0.1 * MM
    rms = float(np.sqrt(np.mean(errs**2)))
    assert rms / 3 < float(np.sqrt(np.mean(np.square(fles)))) < 3 * rms
    d = s.to_dict()
    assert set(d["ct_fle_mm"]) == {"PLM1", "PLM2", "PLM3", "PLM4"} and d["stent_reseat_mm"] == 0


def test_reseating_has_the_stated_size():
    rng = np.random.default_rng(0)
    c = SPREAD.fiducial_points().mean(axis=0)
    T = [reseat_pose(rng, 0.15 * MM, math.radians(0.5), c) for _ in range(400)]
    t = [np.linalg.norm(se3.apply(Ti, c) - c) for Ti in T]
    r = [se3.rotation_distance(Ti, np.eye(4)) for Ti in T]
    assert math.sqrt(np.mean(np.square(t))) == pytest.approx(0.15 * MM, rel=0.1)
    assert math.sqrt(np.mean(np.square(r))) == pytest.approx(math.radians(0.5), rel=0.1)
    with pytest.raises(InputError, match=r"stent reseat: got \(-1\.0, 0\.0\), expected finite"):
        reseat_pose(rng, -1.0, 0.0, c)


def test_reseat_covariance_known_answer():
    s = scan_stent(SPREAD.fiducials, ErrorModel(), 2)
    t, r = s.reseat_spec
    assert (t, r) == (0.15 * MM, math.radians(0.5))
    c = np.mean(list(s.localised_ct.values()), axis=0)
    assert np.trace(s.reseat_covariance(c)) == pytest.approx(t * t)
    # 20 mm from the centroid: the rotation adds 2/3 · r² · d² (two axes of three move it)
    far = s.reseat_covariance(c + np.array([0.0, 0.0, 20 * MM]))
    assert np.trace(far) == pytest.approx(t * t + 2 / 3 * r * r * (20 * MM) ** 2)


def test_the_world_gets_the_localised_plan_and_seats_on_the_reseated_beads():
    phantom = make_phantom(PhantomSpec(stent="spread", n_fiducials=4, voxel=1 * MM))
    w = SimWorld.default(4, phantom=phantom, errors=ErrorModel())
    assert w.stent is not None
    for n, p in phantom.plan.fiducials.items():
        got = w.phantom.plan.fiducials[n]
        assert 0 < np.linalg.norm(got - p) < 0.1 * MM  # the segmentation's, not the truth
        np.testing.assert_allclose(w.fiducial_truth(n), w.stent.at_surgery[n])
    plain = SimWorld.default(4, phantom=phantom)
    np.testing.assert_array_equal(plain.fiducial_truth("PLM2"), phantom.plan.fiducials["PLM2"])
    with pytest.raises(InputError, match=r"fiducial: got PLM9, expected PLM1 / PLM2"):
        w.fiducial_truth("PLM9")
    with pytest.raises(InputError, match=r"fiducials_ct: got 2, expected ≥ 3 beads"):
        scan_stent(dict(list(phantom.plan.fiducials.items())[:2]), ErrorModel(), 0)


def test_a_reseated_stent_moves_the_registration_by_the_reseat():
    """Everything else exact: the registration maps the entry where the reseat says (the
    true patient-to-CT transform differs from the one the fiducials imply), and the
    uncertainty's shared fiducial error carries the stated reseat."""
    phantom = make_phantom(PhantomSpec(stent="spread", n_fiducials=4, voxel=1 * MM))
    model = dataclasses.replace(ErrorModel.ideal(), stent_reseat_mm=0.3, stent_reseat_deg=1.0)
    w = SimWorld.default(5, phantom=phantom, errors=model)
    cal = calibrate(w, np.random.default_rng(5))
    entry = w.implant.entry
    moved = float(np.linalg.norm(se3.apply(w.stent.T_ct_stent, entry) - entry))
    assert moved > 0.05 * MM
    assert cal.target_error == pytest.approx(moved, abs=0.05 * MM)
    assert cal.ct_fle == 0.0 and cal.to_dict()["stent"]["stent_reseat_mm"] > 0
    shared = float(np.trace(cal.fiducial_common_ct))
    assert shared >= float(np.trace(w.stent.reseat_covariance(entry)))
    assert set(cal.to_dict()["fre_per_fiducial_mm"]) == {"PLM1", "PLM2", "PLM3", "PLM4"}
