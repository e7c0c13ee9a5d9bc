"""The simulated operating field: stereo camera, jaw phantom with its plan, markers, motion.

One world for the procedure, the freehand session and the robot (paper Fig. 2): the CT
frame ``ct`` *is* the jaw frame; the jaw rests at ``T_cam_jaw0`` about 0.55 m in front of
the simulated Bumblebee2 and moves by a :class:`~navigation.sim.patient_motion.JawMotion`;
the patient marker (L) is fixed on the stent (``T_ct_patient``, ground truth of the
registration); the handpiece marker (T) and the digitizer (Seven) carry their tips at
``T_tool_tip`` / ``T_digitizer_dtip`` (ground truth of the tip calibrations).

The layout is :mod:`navigation.sim.layout`'s (the default plan's site 36, the camera looking
at the mouth from above the operator's shoulder).  Every marker stays well inside both images
and its LEDs' emission cones in the working poses and in pivoting (±25°).

:meth:`SimWorld.render` draws the given markers (and the patient marker, at the jaw's
pose at ``t``) through the simulated camera.  Centroid noise: the per-pixel sensor noise
of :mod:`navigation.sim.camera` scatters spot centroids by only ~0.003 px, far below a real
tracker's ~0.1 px (LED flicker, shimmer, vibration), so the camera displaces each LED's spot
centre by ``centroid_noise_px`` independently in each image (``SimCameraConfig.
centroid_noise_px``, as in the robot scene) — the detection and triangulation then see it
as a real tracker would.  The sensor
(background, shot noise, ``read_noise`` gray levels of read noise, quantisation) is the
simulated camera's, with the closed-loop options the robot scene uses too
(:meth:`SimCameraConfig.realtime <navigation.sim.camera.SimCameraConfig.realtime>`: read noise
from a pool of pre-drawn fields, the fresh path's per-frame statistics), so a frame renders
in about a millisecond.

With an error model the world is *as built* (:mod:`navigation.sim.as_built`, applied by
:func:`apply_errors`): markers as manufactured, the tracker's rig as calibrated, the stent as
scanned.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from navigation.markers.design_mounting import choose_mounting
from navigation.markers.geometry import MarkerGeometry, default_markers
from navigation.sim.as_built import as_built, calibrated_rig, manufactured
from navigation.sim.camera import SimCameraConfig, SimulatedStereoCamera
from navigation.sim.error_model import ErrorModel
from navigation.sim.layout import (
    AXIS_TILT,
    DIGITIZER_MARKER_IN_TIP,
    DIVOT_OFFSET_CAM,
    ENTRY_CAM,
    PATIENT_OFFSET_CAM,
    TOOL_MARKER_IN_TIP,
    jaw_rest_pose,
    patient_rest_pose,
    tip_marker_design,
    working_R_cam_tip,
)
from navigation.sim.marker_leds import marker_leds
from navigation.sim.patient_motion import JawMotion, PatientMotion
from navigation.sim.scene import DEFAULT_ROLES
from navigation.sim.stent_scan import StentScan
from navigation.tracking.tracker import Tracker, TrackerConfig
from navigation.vision.camera import StereoRig, bumblebee2
from navigation.vision.frames import StereoFrame
from planning import se3
from planning.errors import InputError
from planning.phantom import Phantom, make_phantom
from planning.plan import Implant
from planning.se3 import Array


@dataclass
class SimWorld:
    """A simulated operating field (module docstring).  Poses [m]; ``T_a_b`` = b in a.

    rig, camera: the stereo rig and its simulated camera (its own seeded sensor noise).
    markers: role (``tool``, ``patient``, ``digitizer``) → marker geometry.
    phantom: CT volume + plan; ``ct`` = the jaw frame.
    T_cam_jaw0: the rest pose of ``ct`` in ``cam``.
    motion: the jaw's motion about its rest pose.
    T_ct_patient, T_tool_tip, T_digitizer_dtip: TRUE registration / tip calibrations.
    centroid_noise_px: per-image LED centroid noise σ [px] (0 = none): the camera's
        ``config.centroid_noise_px``, which it must equal.
    seed: the seed the world was made with (the camera's).
    true_markers: role → the marker *as manufactured* (what the camera sees; default the
        design in ``markers``, which is what the tracker knows).
    tracker_rig: the rig the tracker is given (default ``rig``, the renderer's: exact);
        :meth:`default` with an error model gives it the project's own stereo calibration.
    led_tolerance_spec: the markers' stated LED tolerance [m] (per-axis σ) that the tracker
        is told (:attr:`TrackerConfig.led_tolerance`): the maker's figure, the σ of the
        offsets ``true_markers`` are drawn with — never the offsets themselves.
    stent: the stent as scanned and seated (:func:`navigation.sim.stent_scan.scan_stent`;
        default ``None``: the plan's fiducials are the TRUE beads and the stent sits as at
        the scan).  With it, ``phantom.plan``'s fiducials are the CT-localised ones and
        :meth:`fiducial_truth` the reseated TRUE beads.
    """

    rig: StereoRig
    camera: SimulatedStereoCamera
    markers: dict[str, MarkerGeometry]
    phantom: Phantom
    T_cam_jaw0: Array
    motion: JawMotion
    T_ct_patient: Array
    T_tool_tip: Array
    T_digitizer_dtip: Array
    centroid_noise_px: float = 0.1
    seed: int = 0
    true_markers: dict[str, MarkerGeometry] | None = None
    tracker_rig: StereoRig | None = None
    led_tolerance_spec: float = 0.0
    stent: StentScan | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.rig, StereoRig):
            raise InputError(field="rig", value=type(self.rig).__name__, expected="a StereoRig")
        if not isinstance(self.camera, SimulatedStereoCamera):
            raise InputError(
                field="camera", value=type(self.camera).__name__,
                expected="a SimulatedStereoCamera",
            )  # fmt: skip
        if not isinstance(self.phantom, Phantom):
            raise InputError(
                field="phantom", value=type(self.phantom).__name__, expected="a Phantom"
            )
        if not isinstance(self.motion, JawMotion):
            raise InputError(
                field="motion", value=type(self.motion).__name__, expected="a JawMotion"
            )
        for role, geom in self.markers.items():
            if not isinstance(geom, MarkerGeometry):
                raise InputError(
                    field=f"markers[{role!r}]", value=type(geom).__name__,
                    expected="a MarkerGeometry",
                )  # fmt: skip
        if "patient" not in self.markers:
            raise InputError(
                field="markers", value=sorted(self.markers), expected="a 'patient' role"
            )
        for name in ("T_cam_jaw0", "T_ct_patient", "T_tool_tip", "T_digitizer_dtip"):
            setattr(self, name, se3.validate_transform(getattr(self, name), name))
        v = self.centroid_noise_px
        if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v <= 5):
            raise InputError(field="centroid_noise_px", value=v, expected="0–5 px")
        if not math.isclose(v, self.camera.config.centroid_noise_px, abs_tol=1e-12):
            raise InputError(
                field="centroid_noise_px", value=v,
                expected=f"the camera's {self.camera.config.centroid_noise_px} px",
            )  # fmt: skip

    # --- construction -------------------------------------------------------------------

    @classmethod
    def default(
        cls,
        seed: int = 0,
        motion: JawMotion | None = None,
        centroid_noise_px: float = 0.1,
        *,
        phantom: Phantom | None = None,
        read_noise: float = 1.5,
        errors: ErrorModel | None = None,
        patient_mounting: str = "face-on",
    ) -> SimWorld:
        """The default world (module docstring) around ``phantom`` (default: the synthetic
        jaw phantom with its site-36 plan); the layout is fixed by the phantom's first
        implant.  ``motion`` defaults to :meth:`PatientMotion.still`; ``seed`` seeds the
        camera (``read_noise`` [gray levels] of read noise, ``centroid_noise_px`` [px] per
        image).  With ``errors`` (:class:`~navigation.sim.error_model.ErrorModel`) its
        centroid noise replaces ``centroid_noise_px``, the markers are as manufactured and the
        tracker's rig is calibrated (:func:`apply_errors`); without, today's exact world.
        ``patient_mounting``: ``face-on`` (the marker's normal at the camera) or ``chosen``
        (tilted about its column to the smallest predicted tip error at the planned entry,
        :func:`navigation.markers.design_mounting.choose_mounting`, for the camera's rig and
        centroid noise)."""
        if patient_mounting not in ("face-on", "chosen"):
            raise InputError(
                field="patient_mounting", value=patient_mounting, expected="face-on | chosen"
            )
        if errors is not None:
            centroid_noise_px = float(errors.centroid_noise_px)
        phantom = make_phantom() if phantom is None else phantom
        if not isinstance(phantom, Phantom):
            raise InputError(field="phantom", value=type(phantom).__name__, expected="a Phantom")
        implant = phantom.plan.implant()
        rig = bumblebee2()
        camera = SimulatedStereoCamera(
            rig,
            SimCameraConfig.realtime(read_noise=read_noise, centroid_noise_px=centroid_noise_px),
            seed=seed,
        )
        T_cam_jaw0 = jaw_rest_pose(implant)
        T_cam_patient0 = patient_rest_pose()
        geoms = {m.name: m for m in default_markers()}
        if patient_mounting == "chosen":
            T_cam_patient0 = choose_mounting(
                geoms[DEFAULT_ROLES["patient"]], T_cam_patient0, ENTRY_CAM, rig,
                max(centroid_noise_px, 0.02),
                led_tolerance=0.0 if errors is None else errors.led_position_error_mm * 1e-3,
            ).T_cam_marker  # fmt: skip
        world = cls(
            rig=rig,
            camera=camera,
            markers={role: geoms[name] for role, name in DEFAULT_ROLES.items()},
            phantom=phantom,
            T_cam_jaw0=T_cam_jaw0,
            motion=PatientMotion.still() if motion is None else motion,
            T_ct_patient=se3.invert(T_cam_jaw0) @ T_cam_patient0,
            T_tool_tip=tip_marker_design(TOOL_MARKER_IN_TIP),
            T_digitizer_dtip=tip_marker_design(DIGITIZER_MARKER_IN_TIP),
            centroid_noise_px=centroid_noise_px,
            seed=seed,
        )
        return world if errors is None else apply_errors(world, errors)

    def with_plan(self, implant: Implant) -> SimWorld:
        """The same world (layout, markers, motion, seeds) with ``implant`` as the plan's
        first implant (a perturbed plan for a campaign trial)."""
        if not isinstance(implant, Implant):
            raise InputError(field="implant", value=type(implant).__name__, expected="an Implant")
        plan = replace(self.phantom.plan, implants=(implant, *self.phantom.plan.implants[1:]))
        return replace(self, phantom=replace(self.phantom, plan=plan))

    # --- ground truth ------------------------------------------------------------------

    @property
    def implant(self) -> Implant:
        """The planned implant the world is laid out for (the plan's first)."""
        return self.phantom.plan.implant()

    def fiducial_truth(self, name: str) -> Array:
        """The TRUE centre [m, ct] of bead ``name`` at surgery (where a digitizer seats):
        the reseated bead with a :attr:`stent`, else the plan's fiducial."""
        plan = self.phantom.plan
        if name not in plan.fiducials:
            raise InputError(field="fiducial", value=name, expected=" / ".join(plan.fiducials))
        if self.stent is None:
            return np.array(plan.fiducials[name], dtype=float)
        return self.stent.at_surgery[name]

    def marker_name(self, role: str) -> str:
        """The marker (pattern) name of ``role`` — the key of the tracker's results."""
        if role not in self.markers:
            raise InputError(field="role", value=role, expected=" / ".join(self.markers))
        return self.markers[role].name

    def T_cam_ct(self, t: float) -> Array:
        """The jaw (ct) frame in ``cam`` at time ``t`` [s] (with the patient's motion)."""
        return self.T_cam_jaw0 @ self.motion.T_world_jaw(t)

    def T_cam_patient(self, t: float) -> Array:
        """The TRUE patient marker pose in ``cam`` at ``t`` [s]."""
        return self.T_cam_ct(t) @ self.T_ct_patient

    def T_cam_path(self, t: float) -> Array:
        """The planned path frame (entry, z toward the apex) in ``cam`` at ``t`` [s]."""
        return self.T_cam_ct(t) @ self.implant.T_ct_path

    def T_ct_tip_working(self, depth: float = 0.0) -> Array:
        """The working pose of the drill tip in ct: on the planned axis at ``depth`` [m]
        from the entry, z along the axis, the roll at which the handpiece marker faces the
        camera."""
        imp = self.implant
        R_cam_tip = working_R_cam_tip(self.T_cam_jaw0[:3, :3] @ imp.axis)
        R_ct_tip = self.T_cam_jaw0[:3, :3].T @ R_cam_tip
        return se3.make_transform(R_ct_tip, imp.point_at(depth))

    def T_cam_tool(self, T_cam_tip: ArrayLike) -> Array:
        """The handpiece marker pose for a drill-tip pose in ``cam``."""
        return se3.validate_transform(T_cam_tip, "T_cam_tip") @ se3.invert(self.T_tool_tip)

    def T_cam_digitizer(self, T_cam_dtip: ArrayLike) -> Array:
        """The digitizer marker pose for a digitizer-tip pose in ``cam``."""
        return se3.validate_transform(T_cam_dtip, "T_cam_dtip") @ se3.invert(self.T_digitizer_dtip)

    def digitizer_pose_at(
        self,
        point_ct: ArrayLike,
        t: float = 0.0,
        rng: np.random.Generator | None = None,
        max_tilt: float = math.radians(10.0),
    ) -> Array:
        """A TRUE digitizer marker pose ``T_cam_digitizer`` with its tip on ``point_ct``
        [m] at ``t`` [s]: the pen along the drill's working direction, tilted by up to
        ``max_tilt`` [rad] at random (``rng``), the marker facing the camera."""
        p = se3.as_array(point_ct, (3,), "point_ct")
        T_ct_dtip = self.T_ct_tip_working()
        T_ct_dtip[:3, 3] = p
        if rng is not None and max_tilt > 0:
            R = _random_rotation(rng, max_tilt)
            T_ct_dtip[:3, :3] = R @ T_ct_dtip[:3, :3]
        return self.T_cam_digitizer(self.T_cam_ct(t) @ T_ct_dtip)

    def pivot_poses(
        self,
        role: str,
        n: int,
        rng: np.random.Generator,
        max_tilt: float = math.radians(25.0),
        pivot_cam: ArrayLike | None = None,
    ) -> Array:
        """``n`` TRUE marker poses (n, 4, 4) of ``role`` (``tool`` or ``digitizer``) pivoting
        about its tip in a divot at ``pivot_cam`` [m] (default: a divot beside the jaw):
        random rotations of up to ``max_tilt`` [rad] (tilts and roll) from the working
        orientation, so the marker keeps facing the camera."""
        if role not in ("tool", "digitizer"):
            raise InputError(field="role", value=role, expected="tool | digitizer")
        if not (isinstance(n, (int, np.integer)) and n >= 3):
            raise InputError(field="n", value=n, expected="an integer ≥ 3")
        if not (math.isfinite(max_tilt) and 0 < max_tilt <= math.radians(45)):
            raise InputError(field="max_tilt", value=max_tilt, expected="0–45° in rad")
        divot = (
            self.T_cam_jaw0[:3, :3] @ self.implant.entry + self.T_cam_jaw0[:3, 3] + DIVOT_OFFSET_CAM
            if pivot_cam is None
            else se3.as_array(pivot_cam, (3,), "pivot_cam")
        )
        R0 = self.T_cam_jaw0[:3, :3] @ self.T_ct_tip_working()[:3, :3]
        T_marker_tip = self.T_tool_tip if role == "tool" else self.T_digitizer_dtip
        T_tip_marker = se3.invert(T_marker_tip)
        out = np.empty((int(n), 4, 4))
        for k in range(int(n)):
            T_cam_tip = se3.make_transform(_random_rotation(rng, max_tilt) @ R0, divot)
            out[k] = T_cam_tip @ T_tip_marker
        return out

    # --- images --------------------------------------------------------------------------

    def leds(
        self, T_cam_marker: dict[str, ArrayLike], occluded: dict[str, list[int]] | None = None
    ) -> tuple[Array, Array, np.ndarray]:
        """TRUE LED positions (N, 3) [m, cam], normals (N, 3) and hidden flags (N,) of the
        markers in ``T_cam_marker`` (role → pose), in the dict's order
        (:func:`navigation.sim.marker_leds.marker_leds`; the markers as manufactured)."""
        geoms = self.markers if self.true_markers is None else self.true_markers
        return marker_leds(geoms, T_cam_marker, occluded)

    def render(
        self,
        t: float,
        T_cam_marker: dict[str, ArrayLike],
        stray: int = 0,
        occluded: dict[str, list[int]] | None = None,
        *,
        with_patient: bool = True,
    ) -> StereoFrame:
        """Render the stereo frame taken at ``t`` [s] of the markers ``T_cam_marker``
        (role → TRUE pose in ``cam``) plus — unless given or ``with_patient`` is false —
        the patient marker at :meth:`T_cam_patient` ``(t)``.  ``stray``: random
        reflections per image; ``occluded``: role → hidden LED indices."""
        if not math.isfinite(t):
            raise InputError(field="t", value=t, expected="a finite time [s]")
        poses = dict(T_cam_marker)
        if with_patient and "patient" not in poses:
            poses = {"patient": self.T_cam_patient(t), **poses}
        leds, normals, hidden = self.leds(poses, occluded)
        return self.camera.render(leds, normals, hidden, stray, t)

    def tracker(
        self,
        config: TrackerConfig | None = None,
        markers: Mapping[str, MarkerGeometry] | None = None,
        led_tolerance: float | None = None,
    ) -> Tracker:
        """A tracker for this world's rig and markers (noise model from the centroid noise).
        ``markers``: role → the geometry the tracker is given instead of the design (a
        characterised marker, :mod:`navigation.sim.characterisation`); ``led_tolerance``
        [m]: the LEDs' per-axis σ its refit assumes (default the stated
        :attr:`led_tolerance_spec`)."""
        cfg = config or TrackerConfig(
            centroid_noise_px=max(self.centroid_noise_px, 0.05),
            led_tolerance=self.led_tolerance_spec if led_tolerance is None else led_tolerance,
        )
        rig = self.rig if self.tracker_rig is None else self.tracker_rig
        known = {**self.markers, **(markers or {})}
        for role, geom in known.items():
            if role not in self.markers or geom.name != self.markers[role].name:
                raise InputError(
                    field=f"markers[{role!r}]", value=getattr(geom, "name", geom),
                    expected=f"a role of {sorted(self.markers)} with its marker's name",
                )  # fmt: skip
        return Tracker(rig, [known[role] for role in self.markers], cfg)


def apply_errors(world: SimWorld, errors: ErrorModel) -> SimWorld:
    """``world`` with the markers as manufactured and, for ``stereo_calibration =
    "calibrated"``, the tracker's rig from the project's own calibration (seeded from the
    world's seed; the centroid noise is the camera's, set by :meth:`SimWorld.default`); the
    stent scanned and seated (:func:`~navigation.sim.stent_scan.scan_stent`): the plan is given
    the CT-localised fiducials (``ct_localisation = "segmented"``)."""
    b = as_built(world.markers, world.rig, world.phantom.plan.fiducials, world.seed, errors)
    plan = replace(world.phantom.plan, fiducials=b.stent.localised_ct)
    return replace(
        world, true_markers=b.true_markers, tracker_rig=b.tracker_rig,
        led_tolerance_spec=b.led_tolerance_spec, phantom=replace(world.phantom, plan=plan),
        stent=b.stent,
    )  # fmt: skip


def _random_rotation(rng: np.random.Generator, max_angle: float) -> Array:
    """A random rotation about a uniform axis by an angle ≤ ``max_angle`` [rad] (area-uniform
    in the tilt disc)."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return Rotation.from_rotvec(axis * max_angle * math.sqrt(rng.uniform())).as_matrix()


__all__ = [
    "AXIS_TILT",
    "DIGITIZER_MARKER_IN_TIP",
    "DIVOT_OFFSET_CAM",
    "ENTRY_CAM",
    "PATIENT_OFFSET_CAM",
    "TOOL_MARKER_IN_TIP",
    "SimWorld",
    "apply_errors",
    "calibrated_rig",
    "manufactured",
]
