"""The patient marker's mounting chosen for the site from the predicted tip error."""

from __future__ import annotations

import math

import numpy as np
import pytest

from navigation.markers.design_mounting import choose_mounting, mounting_tip_error, tilted
from navigation.markers.geometry import default_marker
from navigation.sim.world import ENTRY_CAM, SimWorld
from navigation.vision.camera import bumblebee2
from planning import se3
from planning.errors import InputError

RIG = bumblebee2()
L = default_marker("L")
P_MARKER = np.array([-0.03, 0.075, 0.55])  # the stent marker beside the site, cam [m]


def _face_on(p: np.ndarray) -> np.ndarray:
    return se3.frame_from_z(-p / np.linalg.norm(p), p, (1.0, 0.0, 0.0))


def test_a_tilt_about_the_column_beats_face_on_at_the_site() -> None:
    T0 = _face_on(P_MARKER)
    m = choose_mounting(L, T0, ENTRY_CAM, RIG, 0.1)
    assert m.face_on_error == pytest.approx(mounting_tip_error(L, T0, ENTRY_CAM, RIG, 0.1))
    # face-on, the column's rotation moves the foot LED along the rays (2Z/B worse than
    # across): the chosen tilt more than halves the error at the site
    assert m.tip_error < 0.5 * m.face_on_error
    assert math.radians(20.0) <= abs(m.tilt) <= math.radians(45.0)
    assert np.allclose(m.T_cam_marker, tilted(T0, L, m.axis, m.tilt))
    # the tilt keeps the LED centroid where it was
    c = L.leds.mean(axis=0)
    assert np.allclose(se3.apply(m.T_cam_marker, c), se3.apply(T0, c), atol=1e-12)


def test_the_world_mounts_its_patient_marker_as_chosen() -> None:
    face = SimWorld.default(seed=0)
    chosen = SimWorld.default(seed=0, patient_mounting="chosen")
    sigma = face.centroid_noise_px
    T_face, T_chosen = face.T_cam_patient(0.0), chosen.T_cam_patient(0.0)
    m = face.markers["patient"]
    e_face = mounting_tip_error(m, T_face, ENTRY_CAM, face.rig, sigma)
    e_chosen = mounting_tip_error(m, T_chosen, ENTRY_CAM, face.rig, sigma)
    assert e_chosen < 0.5 * e_face
    # and the tracker still sees it whole
    res = chosen.tracker().process(chosen.render(0.0, {"patient": T_chosen}))
    assert res.markers[m.name].has_pose
    with pytest.raises(InputError, match="patient_mounting"):
        SimWorld.default(seed=0, patient_mounting="sideways")


def test_bad_ranges_are_refused() -> None:
    T0 = _face_on(P_MARKER)
    with pytest.raises(InputError, match="max_tilt"):
        choose_mounting(L, T0, ENTRY_CAM, RIG, 0.1, max_tilt=math.radians(90))
    with pytest.raises(InputError, match="step"):
        choose_mounting(L, T0, ENTRY_CAM, RIG, 0.1, step=0.0)
    with pytest.raises(InputError, match="led_tolerance"):
        mounting_tip_error(L, T0, ENTRY_CAM, RIG, 0.1, led_tolerance=-1.0)
    with pytest.raises(InputError, match="axis"):
        choose_mounting(L, T0, ENTRY_CAM, RIG, 0.1, axis=(0.0, 0.0, 0.0))
