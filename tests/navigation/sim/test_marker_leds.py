"""Markers' LEDs placed in the camera frame (navigation.sim.marker_leds)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from navigation.markers.geometry import default_markers
from navigation.sim.marker_leds import marker_leds, posed_leds
from planning import se3
from planning.errors import InputError


@pytest.fixture
def markers():
    g = {m.name: m for m in default_markers()}
    return {"tool": g["T"], "patient": g["L"]}


def test_leds_follow_the_pose(markers):
    T = se3.make_transform(se3.from_rotvec([0.1, -0.2, 0.3])[:3, :3], (0.01, 0.02, 0.5))
    g = markers["tool"]
    p, n = posed_leds(g, T)
    np.testing.assert_allclose(p, se3.apply(T, g.leds), atol=1e-15)
    normal = (0.0, 0.0, 1.0) if g.normal is None else g.normal
    np.testing.assert_allclose(n, np.repeat((T[:3, :3] @ normal)[None], g.n_leds, 0))
    flat = dataclasses.replace(g, normal=None)  # no normal: the marker's +z
    np.testing.assert_allclose(posed_leds(flat, T)[1][0], T[:3, 2])


def test_several_markers_in_order_with_occlusions(markers):
    poses = {"patient": np.eye(4), "tool": se3.make_transform(np.eye(3), (0, 0, 0.1))}
    p, n, hidden = marker_leds(markers, poses, {"tool": [1]})
    n_p, n_t = markers["patient"].n_leds, markers["tool"].n_leds
    assert p.shape == (n_p + n_t, 3) and n.shape == p.shape
    np.testing.assert_allclose(p[:n_p], markers["patient"].leds)
    assert hidden.tolist() == [False] * n_p + [False, True] + [False] * (n_t - 2)
    empty = marker_leds(markers, {})
    assert [a.shape[0] for a in empty] == [0, 0, 0]


def test_bad_requests_are_refused(markers):
    with pytest.raises(InputError, match="T_cam_marker: got drill, expected tool / patient"):
        marker_leds(markers, {"drill": np.eye(4)})
    with pytest.raises(InputError, match=r"occluded\['tool'\]: got 9"):
        marker_leds(markers, {"tool": np.eye(4)}, {"tool": [9]})
    with pytest.raises(InputError, match=r"occluded\['patient'\]"):
        marker_leds(markers, {"tool": np.eye(4)}, {"patient": [0]})
