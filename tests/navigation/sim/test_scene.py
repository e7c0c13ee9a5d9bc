"""The simulated drilling scene: its ground truth obeys paper eq. 1 and is visible to the rig."""

from __future__ import annotations

import numpy as np
import pytest

from navigation.guidance.chain import TransformChain
from navigation.markers.geometry import default_markers
from navigation.sim.scene import DEFAULT_ROLES, SimScene
from navigation.vision.camera import bumblebee2
from planning.se3 import from_mm, validate_transform


@pytest.fixture
def scene():
    return SimScene({m.name: m for m in default_markers()}, DEFAULT_ROLES)


@pytest.mark.parametrize("t", [0.0, 0.7, 2.9, 3.0, 5.5])
def test_ground_truth_obeys_the_chain(scene, t):
    chain = TransformChain(scene.T_ct_path, scene.T_ct_patient, scene.T_tool_tip)
    T = chain.T_path_tip(scene.pose("patient", t), scene.pose("tool", t))
    np.testing.assert_allclose(T, scene.T_path_tip(t), atol=1e-12)
    info = scene.chain_info()  # the mm form stored in recordings gives the same chain
    again = TransformChain(
        from_mm(info["T_ct_path"]), from_mm(info["T_ct_patient"]), from_mm(info["T_tool_tip"])
    )
    np.testing.assert_allclose(again.T_path_tip(scene.pose("patient", t), scene.pose("tool", t)),
                               T, atol=1e-12)  # fmt: skip
    assert info["planned_depth_mm"] == pytest.approx(10.0)


def test_drilling_cycle_reaches_planned_depth(scene):
    depths = [scene.T_path_tip(t)[2, 3] for t in np.linspace(0, scene.PERIOD, 61)]
    assert min(depths) == pytest.approx(-0.005) and max(depths) == pytest.approx(0.010)
    for t in np.linspace(0, 6, 13):
        validate_transform(scene.pose("tool", t))
        lateral = np.hypot(*scene.T_path_tip(t)[:2, 3])
        assert lateral <= 0.0005 * np.sqrt(2) + 1e-12


def test_every_led_is_in_view_and_faces_the_camera(scene):
    rig = bumblebee2()
    for t in np.linspace(0, 6, 7):
        leds, normals, _ = scene(t)
        assert leds.shape == (15, 3) and normals.shape == (15, 3)
        pl, pr = rig.project(leds)
        assert rig.left.in_image(pl).all() and rig.right.in_image(pr).all()
        to_cam = -leds / np.linalg.norm(leds, axis=1, keepdims=True)
        assert np.all(np.sum(normals * to_cam, axis=1) > np.cos(np.radians(45)))
