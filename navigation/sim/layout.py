"""The default operating field's rest layout: where the jaw, the markers and the divot sit.

The layout of :meth:`navigation.sim.world.SimWorld.default` (the default plan's site 36, in
the rest ``cam``): planned entry at :data:`ENTRY_CAM` (50, 30, 550) mm, the drill axis
:data:`AXIS_TILT` (45°) down from the optical axis — the camera looks at the mouth from above
the operator's shoulder — the handpiece marker up the drill and facing the camera in the
working pose, the patient marker 80 mm to the left of and 45 mm below the site, facing the
camera, a pivot-calibration divot beside the site.  Poses [m]; ``T_a_b`` = b in a.
"""

from __future__ import annotations

import math

import numpy as np

from planning import se3
from planning.plan import Implant
from planning.se3 import Array

#: Rest layout in ``cam`` [m] (module docstring).
ENTRY_CAM = np.array([0.05, 0.03, 0.55])
AXIS_TILT = math.radians(45.0)  #: drill axis from the optical axis, pointing down
#: The handpiece marker in the tip frame [m]: 75 mm up the drill, 30 mm toward the camera.
TOOL_MARKER_IN_TIP = np.array([0.0, -0.030, -0.075])
#: The digitizer marker in its tip frame [m]: a 100 mm pen.
DIGITIZER_MARKER_IN_TIP = np.array([0.0, -0.020, -0.100])
#: The patient marker relative to the planned entry, in the rest ``cam`` [m].
PATIENT_OFFSET_CAM = np.array([-0.080, 0.045, 0.0])
#: The pivot-calibration divot relative to the planned entry, in the rest ``cam`` [m].
DIVOT_OFFSET_CAM = np.array([0.030, 0.0, -0.010])


def facing(p_cam: Array) -> Array:
    """Rotation of a marker at ``p_cam`` whose normal (+z) points straight at the camera."""
    n = -p_cam / np.linalg.norm(p_cam)
    return se3.frame_from_z(n, (0, 0, 0), (1.0, 0.0, 0.0))[:3, :3]


def working_R_cam_tip(axis_cam: Array) -> Array:
    """The drill-tip orientation of the working pose: z along ``axis_cam``, x the camera's
    x projected (the roll at which the handpiece marker faces the camera)."""
    return se3.frame_from_z(axis_cam, (0, 0, 0), (1.0, 0.0, 0.0))[:3, :3]


def axis_cam() -> Array:
    """The planned drill axis in the rest ``cam``: :data:`AXIS_TILT` down from the optical
    axis."""
    return np.array([0.0, math.sin(AXIS_TILT), math.cos(AXIS_TILT)])


def jaw_rest_pose(implant: Implant) -> Array:
    """``T_cam_jaw0``: the jaw (ct) frame at rest, the implant's entry at :data:`ENTRY_CAM`,
    its axis onto :func:`axis_cam` and the ct y (along the jaw) onto cam x."""
    u1 = implant.axis
    u2 = np.array([0.0, 1.0, 0.0]) - u1[1] * u1
    u2 /= np.linalg.norm(u2)
    v1 = axis_cam()
    v2 = np.array([1.0, 0.0, 0.0])
    U = np.column_stack([u1, u2, np.cross(u1, u2)])
    V = np.column_stack([v1, v2, np.cross(v1, v2)])
    R_cam_ct = V @ U.T
    return se3.make_transform(R_cam_ct, ENTRY_CAM - R_cam_ct @ implant.entry)


def tip_marker_design(marker_in_tip: Array) -> Array:
    """``T_marker_tip`` of a tool carrying its marker at ``marker_in_tip`` [m, tip frame],
    turned so that the marker faces the camera in the working pose at the entry."""
    R_cam_tip = working_R_cam_tip(axis_cam())
    p_cam = ENTRY_CAM + R_cam_tip @ marker_in_tip
    R_tip_marker = R_cam_tip.T @ facing(p_cam)
    return se3.invert(se3.make_transform(R_tip_marker, marker_in_tip))


def patient_rest_pose() -> Array:
    """``T_cam_patient0``: the patient marker at rest, :data:`PATIENT_OFFSET_CAM` from the
    entry, facing the camera."""
    p_patient = ENTRY_CAM + PATIENT_OFFSET_CAM
    return se3.make_transform(facing(p_patient), p_patient)


__all__ = [
    "AXIS_TILT",
    "DIGITIZER_MARKER_IN_TIP",
    "DIVOT_OFFSET_CAM",
    "ENTRY_CAM",
    "PATIENT_OFFSET_CAM",
    "TOOL_MARKER_IN_TIP",
    "axis_cam",
    "facing",
    "jaw_rest_pose",
    "patient_rest_pose",
    "tip_marker_design",
    "working_R_cam_tip",
]
