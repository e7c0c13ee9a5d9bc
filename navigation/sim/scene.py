"""A simulated drilling scene: the embedded default input of ``dentnav serve`` and the benches.

The paper's prototype (Fig. 2): a patient-reference marker on the jaw stent, the handpiece
marker on the drill, a digitizer; the simulated Bumblebee2 watches them
(:mod:`navigation.sim.camera`) and the tracker turns the images into poses.  :class:`SimScene`
moves the drill along a planned path and knows the ground truth of the transform chain of
paper eq. 1 (registration ``T_ct_patient``, plan ``T_ct_path``, tip calibration
``T_tool_tip``), so a run's ``TipToPath`` and guidance can be checked against the truth.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from navigation.markers.geometry import MarkerGeometry, default_markers
from navigation.sim.camera import SimulatedSource, SimulatedStereoCamera
from navigation.sim.marker_leds import posed_leds
from navigation.tracking.pose_source import TrackerPoseSource
from navigation.tracking.tracker import Tracker
from navigation.vision.camera import bumblebee2
from planning.se3 import invert, make_transform, to_mm

#: Default marker roles: which pattern sits on which object.
DEFAULT_ROLES = {"tool": "T", "patient": "L", "digitizer": "Seven"}


class SimScene:
    """A deterministic drilling scene for the simulated camera (poses in ``cam`` [m]).

    The patient-reference marker sits 0.55 m in front of the rig, tilted 15°; the planned path
    starts 40 mm to its right, 10 mm deeper, its axis tilted 10° from the camera axis; the
    handpiece's drill tip approaches the entry and drills to the planned depth of 10 mm and
    back (period 6 s), wobbling 0.5 mm and 2° about the plan; the handpiece marker rides
    80 mm up the drill; the digitizer rests below.  Every marker faces the camera.  The
    ground truth of the chain (``T_ct_patient``, ``T_ct_path``, ``T_tool_tip``) is exposed so
    the streamed ``TipToPath`` and guidance can be computed as after a perfect calibration
    and registration.
    """

    PLANNED_DEPTH = 0.010  #: [m]
    PERIOD = 6.0  #: drilling cycle [s]

    def __init__(self, markers: dict[str, MarkerGeometry], roles: dict[str, str]) -> None:
        self.markers = markers
        self.roles = roles
        face = Rotation.from_euler("x", 180, degrees=True)
        self.T_cam_patient = make_transform(
            face * Rotation.from_euler("y", 15, degrees=True), (-0.07, 0.02, 0.55)
        )
        self.T_cam_digitizer = make_transform(
            face * Rotation.from_euler("x", -10, degrees=True), (0.0, -0.09, 0.62)
        )
        T_cam_path = make_transform(Rotation.from_euler("y", 10, degrees=True), (0.0, 0.03, 0.56))
        self.T_patient_path = invert(self.T_cam_patient) @ T_cam_path
        #: registration ground truth: CT frame of the plan (an arbitrary rigid offset)
        self.T_ct_patient = make_transform(
            Rotation.from_euler("zyx", [30, -20, 10], degrees=True), (0.045, 0.06, 0.035)
        )
        self.T_ct_path = self.T_ct_patient @ self.T_patient_path
        #: tip calibration ground truth: the marker 80 mm up the drill, facing back
        T_tip_tool = make_transform(face, (0.03, 0.0, -0.08))
        self.T_tool_tip = invert(T_tip_tool)

    def T_path_tip(self, t: float) -> np.ndarray:
        """The drill tip in the planned path frame at time ``t`` [s]."""
        w = 2 * math.pi / self.PERIOD
        depth = -0.005 + 0.015 * (0.5 - 0.5 * math.cos(w * t))
        lateral = (0.0005 * math.sin(1.3 * w * t), 0.0005 * math.cos(0.9 * w * t))
        tilt = Rotation.from_euler(
            "xy", [2.0 * math.sin(0.7 * w * t), 2.0 * math.cos(0.5 * w * t)], degrees=True
        )
        return make_transform(tilt, (lateral[0], lateral[1], depth))

    def pose(self, role: str, t: float) -> np.ndarray:
        """``T_cam_<role>`` at time ``t`` [s]."""
        if role == "patient":
            return self.T_cam_patient
        if role == "digitizer":
            return self.T_cam_digitizer
        return (
            self.T_cam_patient @ self.T_patient_path @ self.T_path_tip(t) @ invert(self.T_tool_tip)
        )

    def chain_info(self) -> dict[str, Any]:
        """The ground-truth chain in file units (mm), as stored in a recording's ``info``."""
        return {
            "T_ct_path": to_mm(self.T_ct_path).tolist(),
            "T_ct_patient": to_mm(self.T_ct_patient).tolist(),
            "T_tool_tip": to_mm(self.T_tool_tip).tolist(),
            "planned_depth_mm": self.PLANNED_DEPTH * 1000.0,
        }

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, None]:
        leds, normals = [], []
        for role, name in self.roles.items():
            geom = self.markers.get(name)
            if geom is None:
                continue
            p, n = posed_leds(geom, self.pose(role, t))
            leds.append(p)
            normals.append(n)
        return np.concatenate(leds), np.concatenate(normals), None


def simulated_pose_source(
    roles: dict[str, str],
    *,
    n_frames: int,
    fps: float = 48.0,
    stray: int = 2,
    seed: int = 0,
    keep_frames: bool = False,
    markers: list[MarkerGeometry] | None = None,
) -> TrackerPoseSource:
    """The simulated :class:`SimScene`, rendered and tracked: a ``TrackerPoseSource`` whose
    ``scene`` attribute holds the scene (ground truth)."""
    markers = markers if markers is not None else default_markers()
    rig = bumblebee2()
    scene = SimScene({m.name: m for m in markers}, roles)
    frames = SimulatedSource(SimulatedStereoCamera(rig, seed=seed), scene, n_frames, fps, stray)
    source = TrackerPoseSource(frames, Tracker(rig, markers), keep_frames=keep_frames)
    source.scene = scene  # the ground truth, for the chain and the tests
    return source


__all__ = ["DEFAULT_ROLES", "SimScene", "simulated_pose_source"]
