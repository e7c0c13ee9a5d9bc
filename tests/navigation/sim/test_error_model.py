"""The error model: named sources with their provenance, ideal and realistic, files, ablation."""

import json
import math

import numpy as np
import pytest

from navigation.sim.error_model import ABLATABLE, NOT_MODELLED, SOURCES, ErrorModel, resolve
from navigation.sim.world import SimWorld
from planning.errors import FileAccessError, FileFormatError, InputError


def test_every_parameter_has_a_source_and_the_echo_is_complete():
    d = ErrorModel.realistic().to_dict()
    params = [k for k in d if k not in ("sources", "not_modelled")]
    assert set(params) == set(SOURCES)
    assert d["not_modelled"] == list(NOT_MODELLED) and len(NOT_MODELLED) >= 3
    assert d["camera_fps"] == 48.0 and d["led_position_error_mm"] == 0.05


def test_ideal_turns_every_error_off_but_keeps_the_camera():
    i = ErrorModel.ideal()
    assert i.centroid_noise_px == 0 and i.led_position_error_mm == 0
    assert i.stereo_calibration == "exact" and i.latency_jitter_ms == 0
    assert i.camera_fps == ErrorModel().camera_fps and i.latency_ms == ErrorModel().latency_ms


@pytest.mark.parametrize("source", sorted(ABLATABLE))
def test_without_switches_off_exactly_its_parameters(source):
    full, ideal = ErrorModel.realistic(), ErrorModel.ideal()
    off = full.without(source)
    for name in SOURCES:
        expect = getattr(ideal if name in ABLATABLE[source] else full, name)
        assert getattr(off, name) == expect, name


def test_files_and_names(tmp_path):
    f = tmp_path / "e.json"
    f.write_text(json.dumps({"centroid_noise_px": 0.2, "stereo_calibration": "exact"}))
    m = resolve(str(f))
    assert m.centroid_noise_px == 0.2 and m.led_position_error_mm == 0.05
    assert resolve("ideal") == ErrorModel.ideal() and resolve(None) == ErrorModel()
    # the echo reads back
    assert ErrorModel.from_dict(m.to_dict()) == m


def test_bad_models_are_refused(tmp_path):
    with pytest.raises(FileAccessError, match="--errors"):
        resolve(str(tmp_path / "missing.json"))
    bad = tmp_path / "bad.json"
    bad.write_bytes(b"\xff\xfe")
    with pytest.raises(FileFormatError, match="--errors"):
        resolve(str(bad))
    with pytest.raises(InputError, match="expected board_scale_error"):
        ErrorModel.from_dict({"centroid_noise": 1})
    with pytest.raises(InputError, match=r"errors\.centroid_noise_px"):
        ErrorModel(centroid_noise_px=math.nan)
    with pytest.raises(InputError, match=r"errors\.stereo_calibration"):
        ErrorModel(stereo_calibration="perfect")
    with pytest.raises(InputError, match=r"errors\.calibration_pairs"):
        ErrorModel(calibration_pairs=2)
    with pytest.raises(InputError, match="latency_jitter_ms"):
        ErrorModel(latency_ms=2.0, latency_jitter_ms=5.0)
    with pytest.raises(InputError, match="source"):
        ErrorModel().without("gravity")


def test_the_world_applies_the_model():
    """Markers as manufactured (the camera's) differ from the design (the tracker's) by the
    stated tolerance; the tracker's rig is the project's own calibration, close to the true
    rig but not it."""
    plain = SimWorld.default(3)
    assert plain.true_markers is None and plain.tracker_rig is None
    w = SimWorld.default(3, errors=ErrorModel())
    d = np.concatenate([w.true_markers[r].leds - w.markers[r].leds for r in w.markers])
    assert 0.02e-3 < float(np.sqrt(np.mean(d**2))) < 0.09e-3
    rig = w.tracker().rig
    assert rig is w.tracker_rig and rig is not w.rig
    assert abs(rig.baseline - w.rig.baseline) < 0.5e-3 and rig.baseline != w.rig.baseline
    assert abs(rig.left.fx - w.rig.left.fx) / w.rig.left.fx < 0.005
    ideal = SimWorld.default(3, errors=ErrorModel.ideal())
    assert ideal.tracker_rig is None
    assert all(np.array_equal(ideal.true_markers[r].leds, ideal.markers[r].leds) for r in w.markers)


def test_the_robot_sources_have_defaults_sources_and_an_ablation():
    from navigation.sim.error_model import NOT_MODELLED, ROBOT_ABLATABLE, SOURCES

    real, ideal = ErrorModel.realistic(), ErrorModel.ideal()
    for name in ("joint_offset_deg", "link_length_error_mm", "bur_length_error_mm"):
        assert getattr(real, name) > 0 and getattr(ideal, name) == 0 and name in SOURCES
    assert not any("kinematic calibration" in s for s in NOT_MODELLED)
    assert set(ROBOT_ABLATABLE) == {"robot_kinematics", "bur_length", "compliance", "clock_offset"}
    assert not any("clock" in s for s in NOT_MODELLED)
    assert real.camera_clock_offset_ms > 0 and ideal.camera_clock_offset_ms == 0
    assert real.without("clock_offset").camera_clock_offset_ms == 0
    off = real.without("robot_kinematics")
    assert off.joint_offset_deg == 0 and off.link_length_error_mm == 0
    assert off.bur_length_error_mm == real.bur_length_error_mm
    with pytest.raises(InputError, match="bur_length_error_mm"):
        ErrorModel(bur_length_error_mm=-1.0)


def test_the_hole_wall_figures_have_sources_and_bounds():
    """The hole wall's physics (robot.sim.drilling_load.HoleWall): sourced, bounded, and kept
    by the ideal model (physics, not errors)."""
    names = ("bone_wall_stiffness_n_per_mm2", "bur_bending_stiffness_n_per_mm",
             "side_cutting_force_n_per_mm", "hole_clearance_mm")  # fmt: skip
    ideal, real = ErrorModel.ideal(), ErrorModel()
    for name in names:
        assert name in SOURCES and getattr(ideal, name) == getattr(real, name)
    with pytest.raises(InputError, match=r"errors\.side_cutting_force_n_per_mm"):
        ErrorModel(side_cutting_force_n_per_mm=-1.0)
    with pytest.raises(InputError, match=r"errors\.bur_bending_stiffness_n_per_mm"):
        ErrorModel(bur_bending_stiffness_n_per_mm=0.0)
