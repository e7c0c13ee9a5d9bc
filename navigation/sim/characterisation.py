"""The simulated characterisation motion: each marker shown to the camera before calibration.

The countermeasure to the markers as manufactured (``led_position_error_mm`` of
:mod:`navigation.sim.error_model`): before the pivot calibrations the operator holds each
marker — the handpiece's, the digitizer's and the patient's (before it is mounted on the
stent) — in front of the camera and turns it by hand about its centre, ``frames`` frames
with random tilts and roll of up to ``tilt``.  The tracker, which knows only the design,
identifies the marker in every frame; its triangulated LED points (never the world's truth)
and their stereo information matrices (the tracker's own noise model,
:class:`~navigation.tracking.pose_refine.RayNoise`) go to
:func:`navigation.markers.characterise.characterise`, and the characterised geometries
replace the design in the tracker for the rest of the session
(:func:`navigation.sim.calibration.calibrate`, :func:`navigation.sim.freehand.run_session`).

The motion is centred where the marker works (the handpiece at the planned entry, the
digitizer on it, the patient marker at its mounting) so that the same region of the
calibrated rig sees it.  Units: m, rad.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from navigation.markers.characterise import Characterisation, CharacteriseConfig, characterise
from navigation.markers.geometry import MarkerGeometry
from navigation.markers.pose import MarkerStatus
from navigation.sim.world import SimWorld
from navigation.tracking.pose_refine import RayNoise
from navigation.tracking.tracker import Tracker, TrackingResult
from navigation.vision.frames import StereoFrame
from planning import se3
from planning.errors import CalibrationError, GeometryError, InputError
from planning.se3 import Array

#: The roles characterised, in the order they are shown.
ROLES = ("tool", "digitizer", "patient")


@dataclass(frozen=True)
class CharacterisationMotion:
    """How each marker is shown to the camera.

    frames: frames per marker (144: 3 s at 48 Hz — assumed, the order of a tool
        characterisation by hand; the per-LED standard error falls as 1/√frames and at 144
        is ~0.01 mm, a fifth of the 0.05 mm manufacturing error).
    tilt: largest tilt (and roll) from the working orientation [rad] (30°: assumed, a
        marker turned by hand; every LED stays well inside its 70° emission half-angle,
        :class:`~navigation.sim.camera_config.SimCameraConfig`, at the working poses'
        obliqueness).
    camera_fps: the frames' rate [Hz].
    fit: the characterisation's own settings (minimum frames and rotation spread).
    """

    frames: int = 144
    tilt: float = math.radians(30.0)
    camera_fps: float = 48.0
    fit: CharacteriseConfig = field(default_factory=CharacteriseConfig)

    def __post_init__(self) -> None:
        n = self.frames
        if isinstance(n, bool) or not isinstance(n, int) or not 10 <= n <= 10000:
            raise InputError(field="characterise_frames", value=n, expected="an integer 10–10000")
        if not (math.isfinite(self.tilt) and 0 < self.tilt <= math.radians(60.0)):
            raise InputError(field="characterise_tilt", value=self.tilt, expected="0–60° in rad")
        if not (math.isfinite(self.camera_fps) and self.camera_fps > 0):
            raise InputError(field="camera_fps", value=self.camera_fps, expected="> 0 Hz")


def _random_rotation(rng: np.random.Generator, max_angle: float) -> Array:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return Rotation.from_rotvec(axis * max_angle * math.sqrt(rng.uniform())).as_matrix()


def _working_pose(world: SimWorld, role: str) -> Array:
    """The TRUE pose of ``role``'s marker where it works, at rest."""
    if role == "tool":
        return world.T_cam_tool(world.T_cam_jaw0 @ world.T_ct_tip_working())
    if role == "digitizer":
        return world.digitizer_pose_at(world.implant.entry, 0.0)
    if role == "patient":
        return world.T_cam_jaw0 @ world.T_ct_patient
    raise InputError(field="role", value=role, expected=" / ".join(ROLES))


def motion_poses(
    world: SimWorld, role: str, n: int, rng: np.random.Generator, tilt: float
) -> Array:
    """``n`` TRUE poses (n, 4, 4) of ``role``'s marker turned about its LED centroid by up to
    ``tilt`` [rad] from its working pose, every LED inside both images."""
    T0 = _working_pose(world, role)

    def shown(T: Array) -> bool:
        pl, pr = world.rig.project(world.leds({role: T})[0])
        return bool(
            world.rig.left.in_image(pl, 20).all() and world.rig.right.in_image(pr, 20).all()
        )

    return turned_poses(world.markers[role].leds, T0, n, rng, tilt, shown, role)


def turned_poses(
    leds: Array,
    T0: Array,
    n: int,
    rng: np.random.Generator,
    tilt: float,
    shown: Callable[[Array], bool],
    name: str,
) -> Array:
    """``n`` TRUE poses (n, 4, 4) [m, cam] of a marker whose LEDs are ``leds`` (m, 3) [m, its
    frame], turned by hand about their centroid by up to ``tilt`` [rad] from ``T0``, each drawn
    until ``shown(T)`` (the operator keeps the marker shown to the camera).  Raises
    :class:`GeometryError` when 100 draws find no such pose (``name`` names the marker)."""
    c = leds.mean(axis=0)
    c_cam = se3.apply(T0, c)
    out = np.empty((int(n), 4, 4))
    for k in range(int(n)):
        for _ in range(100):
            R = _random_rotation(rng, tilt) @ T0[:3, :3]
            T = se3.make_transform(R, c_cam - R @ c)
            if shown(T):
                out[k] = T
                break
        else:
            raise GeometryError(
                field="characterise_tilt", value=f"{math.degrees(tilt):.1f}°",
                expected=f"poses that keep the {name} marker in view",
            )  # fmt: skip
    return out


def led_points(result: TrackingResult, name: str, n_leds: int) -> Array | None:
    """The triangulated points (n_leds, 3) [m, cam] of marker ``name`` in the design's LED
    order, or ``None`` unless every LED was identified (status ok)."""
    mp = result.markers.get(name)
    if mp is None or mp.status is not MarkerStatus.OK or len(mp.leds_used) != n_leds:
        return None
    index = (result.point_index or {}).get(name, ())
    if len(index) != n_leds:
        return None
    out = np.empty((n_leds, 3))
    out[list(mp.leds_used)] = result.points.points[list(index)]
    return out


def characterise_seen(
    tracker: Tracker,
    design: MarkerGeometry,
    role: str,
    renders: Iterable[Callable[[float], StereoFrame]],
    t0: float,
    camera_fps: float,
    fit: CharacteriseConfig,
) -> tuple[Characterisation, float]:
    """Track the frames of one marker turned by hand — each ``render(t)`` of ``renders`` at
    ``t0``, ``t0 + 1/camera_fps``, … — with ``tracker`` (which knows ``design``; reset before
    and after) and characterise ``design`` from the tracker's own points, weighted by its
    stereo noise: the characterisation of ``role``, and the time after the motion.

    Raises :class:`CalibrationError` when fewer than ``fit.min_frames`` frames are tracked,
    and the errors of :func:`~navigation.markers.characterise.characterise`."""
    noise = RayNoise(tracker.rig, tracker.config.centroid_noise_px)
    t = t0
    tracker.reset()
    seen = []
    for render in renders:
        p = led_points(tracker.process(render(t)), design.name, design.n_leds)
        t += 1.0 / camera_fps
        if p is not None:
            seen.append(p)
    tracker.reset()
    if len(seen) < fit.min_frames:
        raise CalibrationError(
            field=f"{role} characterisation frames tracked", value=len(seen),
            expected=f"≥ {fit.min_frames}",
        )  # fmt: skip
    P = np.stack(seen)
    return characterise(design, P, noise.weights(P), fit), t


def characterise_markers(
    world: SimWorld,
    tracker: Tracker,
    motion: CharacterisationMotion,
    rng: np.random.Generator,
    t0: float,
    stray: int = 0,
) -> tuple[dict[str, Characterisation], float]:
    """Show each marker of :data:`ROLES` to the camera (module docstring) through
    ``tracker`` (which knows the design) from ``t0`` [s]: role → its characterisation, and
    the time after the motion.

    Raises :class:`CalibrationError` when too few frames are tracked, and the errors of
    :func:`~navigation.markers.characterise.characterise`."""
    t = t0
    out: dict[str, Characterisation] = {}
    for role in ROLES:
        poses = motion_poses(world, role, motion.frames, rng, motion.tilt)
        renders = [
            lambda ti, T=T, role=role: world.render(ti, {role: T}, stray, with_patient=False)
            for T in poses
        ]
        out[role], t = characterise_seen(
            tracker, world.markers[role], role, renders, t, motion.camera_fps, motion.fit
        )
    return out, t


__all__ = [
    "ROLES",
    "CharacterisationMotion",
    "characterise_markers",
    "characterise_seen",
    "led_points",
    "motion_poses",
    "turned_poses",
]
