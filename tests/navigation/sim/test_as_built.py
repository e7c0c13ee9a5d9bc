"""The field as built: markers as manufactured, the rig as calibrated, the stent as scanned
(navigation.sim.as_built; the world given them: test_error_model)."""

from __future__ import annotations

import numpy as np

from navigation.markers.geometry import default_markers
from navigation.sim import world as world_module
from navigation.sim.as_built import as_built, calibrated_rig, manufactured
from navigation.sim.error_model import ErrorModel
from navigation.vision.camera import bumblebee2
from planning.phantom import make_phantom


def test_manufactured_moves_each_led_by_sigma():
    g = default_markers()[0]
    assert manufactured(g, 0.0, np.random.default_rng(0)) is g
    built = manufactured(g, 1e-4, np.random.default_rng(0))
    d = built.leds - g.leds
    assert d.shape == g.leds.shape and 0 < float(np.abs(d).max()) < 1e-3
    assert built.name == g.name


def test_as_built_is_seeded_and_ideal_leaves_the_design():
    markers = {m.name: m for m in default_markers()}
    fiducials = make_phantom().plan.fiducials
    rig = bumblebee2()
    ideal = as_built(markers, rig, fiducials, 3, ErrorModel.ideal())
    assert ideal.tracker_rig is None and ideal.led_tolerance_spec == 0.0
    assert all(ideal.true_markers[r] is markers[r] for r in markers)
    model = ErrorModel().without("stereo_calibration")
    a = as_built(markers, rig, fiducials, 3, model)
    b = as_built(markers, rig, fiducials, 3, model)
    for r in markers:
        np.testing.assert_array_equal(a.true_markers[r].leds, b.true_markers[r].leds)
    assert set(a.stent.localised_ct) == set(fiducials)


def test_the_calibrated_rig_is_seeded_and_close():
    rig = bumblebee2()
    cal = calibrated_rig(rig, 5, 12, 0.0)
    again = calibrated_rig(bumblebee2(), 5, 12, 0.0)
    np.testing.assert_array_equal(again.left.K, cal.left.K)
    assert cal is not rig
    assert abs(cal.baseline - rig.baseline) < 0.5e-3
    assert world_module.calibrated_rig is calibrated_rig  # still importable from the world


def test_the_calibration_is_memoised_per_rig_even_after_the_rig_was_used():
    """The same rig, used in between (its rectification cached), hits the memo: one
    calibration per rig and settings; other settings calibrate afresh."""
    rig = bumblebee2()
    cal = calibrated_rig(rig, 6, 10, 0.0)
    rig.rectification  # noqa: B018 - the cached property a pickle key would have caught
    assert calibrated_rig(rig, 6, 10, 0.0) is cal
    assert calibrated_rig(bumblebee2(), 6, 10, 0.0) is cal
    assert calibrated_rig(rig, 7, 10, 0.0) is not cal
