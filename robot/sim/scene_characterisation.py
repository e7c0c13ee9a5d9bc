"""The robot scene's markers characterised before tracking (:mod:`robot.sim.scene`).

Each marker of :data:`CHARACTERISED_ROLES` is turned by hand about its LED centroid at its
working pose (:func:`characterisation_poses`: every LED kept in both images and inside its
emission cone), rendered as manufactured by the scene's camera, tracked by a tracker that
knows the design, and characterised from the tracker's own points
(:func:`navigation.sim.characterisation.characterise_seen`, the freehand calibration's loop).
Units: m, s.
"""

from __future__ import annotations

import numpy as np

from navigation.markers.characterise import Characterisation
from navigation.markers.geometry import MarkerGeometry
from navigation.sim.characterisation import (
    CharacterisationMotion,
    characterise_seen,
    turned_poses,
)
from navigation.tracking.tracker import Tracker
from planning.errors import InputError
from planning.se3 import Array
from robot.sim.camera import LoopCamera, MarkerScene

#: The roles the scene characterises, in the order they are shown.
CHARACTERISED_ROLES = ("tool", "patient")


def characterisation_poses(
    camera: LoopCamera,
    marker: MarkerGeometry,
    T_cam_marker0: Array,
    n: int,
    rng: np.random.Generator,
    tilt: float,
) -> Array:
    """``n`` TRUE poses (n, 4, 4) [m, cam] of ``marker`` (as manufactured) turned by hand about
    its LED centroid by up to ``tilt`` [rad] from ``T_cam_marker0``, every LED drawn in both
    images (inside them by 20 px and inside its emission cone: the operator keeps the marker
    shown to the camera).  Raises :class:`GeometryError` when no such pose is found."""
    n0 = np.array([0.0, 0.0, 1.0]) if marker.normal is None else np.asarray(marker.normal)
    rig = camera.rig

    def shown(T: Array) -> bool:
        R = T[:3, :3]
        leds = marker.leds @ R.T + T[:3, 3]
        sp = camera.render_points(leds, np.broadcast_to(R @ n0, leds.shape))
        return bool(
            sp.visible_left.all() and sp.visible_right.all()
            and rig.left.in_image(sp.left_px, 20).all()
            and rig.right.in_image(sp.right_px, 20).all()
        )  # fmt: skip

    return turned_poses(marker.leds, T_cam_marker0, n, rng, tilt, shown, marker.name)


def characterise_scene_markers(
    scene: MarkerScene,
    tracker: Tracker,
    designs: dict[str, MarkerGeometry],
    working: dict[str, Array],
    motion: CharacterisationMotion,
    rng: np.random.Generator,
    t0: float,
    stray: int = 0,
) -> dict[str, Characterisation]:
    """Show each role of ``working`` (role → its TRUE working pose ``T_cam_<role>``) to
    ``scene``'s camera (the markers as manufactured) through ``tracker`` (which knows the
    ``designs``), from ``t0`` [s]: role → its characterisation from the tracker's
    triangulated points (module docstring).

    Raises :class:`CalibrationError` when too few frames are tracked, and the errors of
    :func:`~navigation.markers.characterise.characterise`."""
    cam = scene.camera
    if not isinstance(cam, LoopCamera):
        raise InputError(field="scene.camera", value=type(cam).__name__, expected="a LoopCamera")
    t = t0
    out: dict[str, Characterisation] = {}
    for role, T0 in working.items():
        poses = characterisation_poses(
            cam, scene.markers[role], T0, motion.frames, rng, motion.tilt
        )
        renders = [
            lambda ti, T=T, role=role: scene.render({role: T}, ti, None, stray) for T in poses
        ]
        out[role], t = characterise_seen(
            tracker, designs[role], role, renders, t, motion.camera_fps, motion.fit
        )
    return out


__all__ = ["CHARACTERISED_ROLES", "characterisation_poses", "characterise_scene_markers"]
