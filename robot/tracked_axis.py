"""The planned axis in the robot base from the optical tracker: the closed loop's axis source.

Per camera frame (tracked poses of the tool marker on the flange and the patient marker on
the stent, available ``latency`` after exposure), with **calibrated** values only — the
hand-eye result (``T_flange_tool``, ``T_base_cam``), the registration (``T_ct_patient``) and
the plan (``T_ct_path``), never the simulation's truth:

1. *where the camera is* — re-estimated from every tool-marker frame through the robot's
   kinematics at the frame's exposure (the online refinement of the hand-eye result)::

       T_base_cam,k = T_base_flange(q_k) · T_flange_tool · T_cam_tool,k⁻¹

   and averaged (:class:`~navigation.tracking.pose_filter.StaticPoseMean`, the hand-eye ``T_base_cam`` as
   its prior).  Anchoring the camera on the tool marker, which is ~0.1 m from the site, makes
   the chain *relative* as paper eq. 1 is: an error of the camera pose's rotation acts over the
   tool-marker-to-site distance instead of the 0.65 m camera-to-site distance.
2. *where the jaw is* — the patient marker's pose in ``cam``, filtered
   (:class:`~navigation.tracking.pose_filter.PoseFilter`: α-β on its LED centroid, a slow gain on its
   orientation, manoeuvre detection for jerks) and extrapolated to the query time.
3. the planned axis in ``base`` (paper eq. 1 with ``T_cam_tool · T_tool_tip`` replaced by the
   robot's kinematics)::

       T_base_path(t) = T_base_cam · T_cam_patient(t) · T_ct_patient⁻¹ · T_ct_path

   with the path frame's velocity (feed-forward of the QP tasks).

Marker ages (``now − (MarkerPose.timestamp − clock_offset)`` of the latest usable pose of each
marker: the stamps are on the camera's clock, ``now`` on the robot's, and
:meth:`TrackedAxis.set_clock_offset` — e.g. the estimate of :mod:`robot.clock_offset` — brings
every stamp onto the robot's clock at ingestion, for the ages, the patient filter and the
monitors alike) go to the supervisor, which holds when either exceeds its stale time.  A frame
that arrives without a usable pose of either marker, or a frame later than a period (+ twice
the tracker's *stated* latency jitter + a margin, :class:`TrackingConfig`) after
the last delivery, makes the estimate *overdue* at once (the loop pauses the feed a frame
before the stale hold); :attr:`TrackedAxis.settled_frames` counts the consecutive frames over
which the axis stayed consistent (:mod:`robot.axis_settle`), what the loop waits for before it
trusts tracking again after a loss.  ``depth_noise`` [m] injects a
Gaussian error, drawn per camera frame, into the tracked depth the depth stop sees (a test of
the stop's margin).  Optional *diagnostic* chains run the same frames with some calibrated values
replaced (e.g. by the truth, for the error budget); they never feed the controller.

Seam: :class:`~robot.pose_feed.PoseFeed` — where the tracked frames come from
(:mod:`robot.pose_feed`: the simulated camera in :mod:`robot.sim.camera`, a tracker thread on a
real camera).  The chain's calibrated values and the camera estimate are
:mod:`robot.tracking_chain`'s.  Units: m, rad, s.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from navigation.tracking.pose_filter import PoseFilter
from planning.errors import InputError
from planning.se3 import Array, invert, mean_transform
from robot.axis_settle import SettleCounter
from robot.loop import AxisEstimate, AxisSource
from robot.model import RobotModel
from robot.monitors import CameraPoseMonitor, PatientJerkMonitor, ToolTipMonitor
from robot.pose_feed import USABLE, PoseFeed, TrackedFrame, usable
from robot.tracking_chain import ChainCalibration, TrackingChain

#: :meth:`TrackedAxis.set_clock_offset` accepts offsets within this [s] (the simulated
#: camera's range).
MAX_CLOCK_OFFSET = 0.1


@dataclass(frozen=True)
class TrackingConfig:
    """Estimator settings (see :mod:`navigation.tracking.pose_filter`).

    alpha_translation / alpha_ray / alpha_rotation: steady gains of the patient-marker filter
    (its LED centroid across / along the camera ray, its orientation).
    maneuver_threshold [σ] / maneuver_alpha: jerk detection (normalised innovations; raw [m]
    without a noise model) and the translation gain while it lasts.
    camera_tau [s]: fading memory of the online camera estimate (``inf`` = running mean);
    camera_prior [s]: weight of the hand-eye ``T_base_cam`` in it; online_camera: False =
    use the hand-eye ``T_base_cam`` only.  max_gap [s]: the filter restarts after a longer
    gap.  depth_noise [m]: injected tracked-depth noise (module docstring).
    settle_lateral / settle_along [m], settle_angle [rad]: a frame's axis is consistent with
    the previous frame's within these (:class:`robot.axis_settle.SettleCounter`,
    :attr:`TrackedAxis.settled_frames`).
    overdue_margin [s]: the next frame is *late* ``period + 2·stated_jitter +
    overdue_margin`` after the last delivery (``AxisEstimate.overdue``).
    stated_jitter [s]: the tracker's stated latency jitter (default 5 ms: the error model's
    ``latency_jitter_ms``, taken as the camera's specification) — a stated figure, never the
    feed's true (simulated) jitter.

    Every field is checked finite (``camera_tau`` may be ``inf``) and in range:
    :class:`~planning.errors.InputError` names it (``TrackingConfig.<name>``).
    """

    alpha_translation: float = 0.2
    alpha_ray: float = 0.1
    alpha_rotation: float = 0.005
    maneuver_threshold: float = 4.0
    maneuver_alpha: float = 0.6
    camera_tau: float = math.inf
    camera_prior: float = 1.0
    online_camera: bool = True
    max_gap: float = 0.5
    depth_noise: float = 0.0
    settle_lateral: float = 1e-4
    settle_along: float = 3e-4
    settle_angle: float = math.radians(0.2)
    overdue_margin: float = 5e-3
    stated_jitter: float = 5e-3

    def __post_init__(self) -> None:
        gain = (lambda v: 0.0 < v <= 1.0, "a gain in (0, 1]")
        positive = (lambda v: v > 0.0, "finite, > 0")
        checks: dict[str, tuple[Callable[[float], bool], str]] = {
            "alpha_translation": gain,
            "alpha_ray": gain,
            "alpha_rotation": gain,
            "maneuver_threshold": (lambda v: v >= 0.0, "finite, ≥ 0 [σ]"),
            "maneuver_alpha": gain,
            "camera_prior": (lambda v: v >= 0.0, "finite, ≥ 0 s"),
            "max_gap": positive,
            "depth_noise": (lambda v: 0.0 <= v <= 5e-3, "0–5 mm [m]"),
            "settle_lateral": positive,
            "settle_along": positive,
            "settle_angle": (lambda v: 0.0 < v < math.pi, "in (0, π) rad"),
            "overdue_margin": (lambda v: 0.0 <= v <= 1.0, "0–1 s"),
            "stated_jitter": (lambda v: 0.0 <= v <= 1.0, "0–1 s"),
        }
        for name, (ok, expected) in checks.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise InputError(field=f"TrackingConfig.{name}", value=v, expected="a number")
            if not (math.isfinite(v) and ok(float(v))):
                raise InputError(field=f"TrackingConfig.{name}", value=v, expected=expected)
        tau = self.camera_tau
        if isinstance(tau, bool) or not isinstance(tau, (int, float)) or not tau > 0.0:
            raise InputError(
                field="TrackingConfig.camera_tau", value=tau, expected="> 0 s (inf: running mean)"
            )
        if not isinstance(self.online_camera, bool):
            raise InputError(
                field="TrackingConfig.online_camera", value=self.online_camera, expected="a bool"
            )


def _chain(calib: ChainCalibration, config: TrackingConfig) -> TrackingChain:
    return TrackingChain(calib, config.online_camera, config.camera_tau, config.camera_prior)


class TrackedAxis(AxisSource):
    """The tracked planned axis in ``base`` (module docstring).

    Parameters
    ----------
    feed: tracked frames.  model: the arm's kinematic model (its per-tick state gives the tip
    for the depth estimate; a private Pinocchio data computes the flange at each frame's
    exposure).  calibration: the chain's calibrated values.  config: estimator settings.
    patient_point: the patient marker's LED centroid in its frame [m] (the filter's reference
    point).  diagnostics: name → calibration of extra chains (never used for control).
    roles: (tool role, patient role) in the frames.  seed: the injected depth noise.
    noise: the camera's noise at a point in ``cam`` → ``(ray, (σ_lateral, σ_ray))``
    (:class:`navigation.tracking.pose_refine.RayNoise`), for the filter's ray split and jerk test.
    monitors: the independent monitors (:mod:`robot.monitors`; default ones when ``None``):
    the camera pose (a frame it calls suspect is not folded into the camera estimate), the
    tool tip, the patient's jerk.  Their verdicts go to the loop with every estimate.
    """

    def __init__(
        self,
        feed: PoseFeed,
        model: RobotModel,
        calibration: ChainCalibration,
        config: TrackingConfig | None = None,
        *,
        patient_point: Array | Iterable[float] = (0.0, 0.0, 0.0),
        diagnostics: Mapping[str, ChainCalibration] | None = None,
        roles: tuple[str, str] = ("tool", "patient"),
        seed: int = 0,
        noise: Callable[[Array], tuple[Array, tuple[float, float]]] | None = None,
        monitors: tuple[CameraPoseMonitor, ToolTipMonitor, PatientJerkMonitor] | None = None,
    ) -> None:
        self.feed, self.model = feed, model
        self.config = config or TrackingConfig()
        c = self.config
        self.chain = _chain(calibration, c)
        self.diagnostics = {k: _chain(v, c) for k, v in (diagnostics or {}).items()}
        self.patient = PoseFilter(
            c.alpha_translation, c.alpha_rotation, np.asarray(patient_point, float),
            c.maneuver_threshold, c.maneuver_alpha, c.max_gap, c.alpha_ray,
        )  # fmt: skip
        self.noise = noise
        self.tool_role, self.patient_role = roles
        self._data = model.model.createData()
        self._flange = model.frame_id(model.flange_frame)
        self._tip = model.frame_id(model.tip_frame)
        self._monitoring = False  # the monitors started (at the first estimate)
        self.camera_monitor, self.tip_monitor, self.jerk_monitor = monitors or (
            CameraPoseMonitor(),
            ToolTipMonitor(),
            PatientJerkMonitor(),
        )
        self._rng = np.random.default_rng(seed)
        #: the camera's clock against the robot's [s] (camera − robot,
        #: :meth:`set_clock_offset`): subtracted from every stamp at ingestion
        self.clock_offset = 0.0
        self.tool_time = -math.inf  # robot time of the latest usable pose of each marker
        self.patient_time = -math.inf
        self.frames = 0
        self.frames_with_tool = 0
        self.frames_with_patient = 0
        self._T: Array | None = None  # axis at _t_axis
        self._t_axis = -math.inf
        self._v = np.zeros(3)
        self._w = np.zeros(3)
        self._noise = 0.0
        self.last_frame: TrackedFrame | None = None
        #: consecutive frames with both markers over which the axis stayed consistent
        self.settled_frames = 0
        self._settle = SettleCounter(c.settle_lateral, c.settle_along, c.settle_angle)
        self._missed = False  # the latest frame lacked a usable pose of a marker
        self._last_delivery = -math.inf  # when frames last arrived [s]
        #: hold the online camera estimate (tool frames not folded into it): set while the
        #: drill is loaded in bone (:class:`robot.tip_fusion.FusedAxis` sets it with its own
        #: hold), where the tool marker is off the kinematics by the arm's deflection, not by
        #: where the camera is; the camera monitor still checks every frame
        self.camera_hold = False

    def set_clock_offset(self, offset: float) -> None:
        """The camera's clock against the robot's, ``offset`` [s] (a frame exposed at robot
        time ``t`` is stamped ``t + offset``; e.g. :func:`robot.clock_offset.
        estimate_clock_offset`): from now on every stamp is taken at ``stamp − offset`` — the
        markers' ages, the patient filter (its prediction to the robot's tick) and the
        monitors.  What was folded in on the previous offset is moved onto the new one (the
        filter and the jerk monitor go on, their steps unchanged).

        Raises:
            InputError: a non-finite offset or one beyond ±0.1 s.
        """
        if isinstance(offset, bool) or not isinstance(offset, (int, float)):
            raise InputError(field="clock_offset", value=offset, expected="a number [s]")
        if not (math.isfinite(offset) and abs(offset) <= MAX_CLOCK_OFFSET):
            raise InputError(
                field="clock_offset", value=offset,
                expected=f"finite, within ±{MAX_CLOCK_OFFSET:g} s",
            )  # fmt: skip
        d = float(offset) - self.clock_offset  # robot times already held move by −d
        self.clock_offset = float(offset)
        if d == 0.0:
            return
        self.tool_time -= d
        self.patient_time -= d
        if self.patient.n:
            self.patient.t -= d
        for ch in (self.chain, *self.diagnostics.values()):
            if math.isfinite(ch.camera.t):
                ch.camera.t -= d
        hist = getattr(self.jerk_monitor, "_hist", None)  # its fit's (t, point) window
        if hist is not None:
            shifted = [(t - d, p) for t, p in hist]
            hist.clear()
            hist.extend(shifted)

    def set_registration(self, T_ct_patient: Array) -> None:
        """Replace the control chain's registration (after digitizing the fiducials)."""
        self.chain.set_registration(T_ct_patient)
        self._T = None

    # --- frames ------------------------------------------------------------------------

    def T_base_flange_at(self, q: Array) -> Array:
        pin.framesForwardKinematics(self.model.model, self._data, q)
        return np.array(self._data.oMf[self._flange].homogeneous)

    def process(self, frame: TrackedFrame) -> None:
        """Fold one tracked frame into the estimates."""
        self.frames += 1
        self.last_frame = frame
        off = self.clock_offset  # stamps on the camera's clock → the robot's
        t, dt = frame.timestamp - off, self.feed.period
        tool = frame.poses.get(self.tool_role)
        if usable(tool):
            T_bf = self.T_base_flange_at(frame.q)
            T_ct = tool.T_cam_marker
            cam = self.camera_monitor.update(
                t, self.chain.camera_from_tool(T_bf, T_ct), T_ct[:3, 3]
            )
            tip_kin = self._data.oMf[self._tip].translation
            T_ft = self.chain.calib.T_flange_tool
            T_tool_tip = invert(T_bf @ T_ft) @ np.array(self._data.oMf[self._tip].homogeneous)
            tip_opt = (self.chain.T_base_cam @ T_ct @ T_tool_tip)[:3, 3]
            self.tip_monitor.update(t, tip_opt, tip_kin)
            held = self.camera_hold
            self.chain.on_tool(
                T_bf, T_ct, t, dt, accept=cam.ok and self.camera_monitor.ok and not held
            )
            for ch in self.diagnostics.values():
                ch.on_tool(T_bf, tool.T_cam_marker, t, dt, accept=not held)
            self.tool_time = max(self.tool_time, tool.timestamp - off)
            self.frames_with_tool += 1
        pat = frame.poses.get(self.patient_role)
        if usable(pat):
            ray = sigma = None
            if self.noise is not None:
                T = pat.T_cam_marker
                ray, sigma = self.noise(T[:3, :3] @ self.patient.point + T[:3, 3])
            t_pat = pat.timestamp - off
            self.patient.update(pat.T_cam_marker, t_pat, ray, sigma)
            T = pat.T_cam_marker
            self.jerk_monitor.update(t_pat, T[:3, :3] @ self.patient.point + T[:3, 3])
            self.patient_time = max(self.patient_time, t_pat)
            self.frames_with_patient += 1
        seen = usable(tool) and usable(pat)
        self._missed = not seen
        T_axis = self.chain.T_base_path(self.patient.predict(t_pat)) if seen else None
        self.settled_frames = self._settle.update(T_axis, self.patient.n <= 1)
        if self.config.depth_noise > 0:
            self._noise = float(self._rng.normal(0.0, self.config.depth_noise))

    def poll(self, t: float, q: Array) -> bool:
        """Process the frames available at ``t``; True when any arrived."""
        frames = self.feed.poll(t, q)
        for fr in frames:
            self.process(fr)
        if frames:
            self._last_delivery = t
        return bool(frames)

    def overdue(self, t: float) -> bool:
        """The latest frame lacked a marker, or the next one is late at ``t`` [s]: later than
        ``period + 2·stated_jitter + overdue_margin`` after the last delivery (the stated
        jitter of :class:`TrackingConfig`, never the feed's own)."""
        c = self.config
        late = self.feed.period + 2.0 * c.stated_jitter + c.overdue_margin
        return self._missed or t - self._last_delivery > late

    # --- estimates ---------------------------------------------------------------------

    def T_cam_patient(self, t: float) -> Array | None:
        """The filtered patient-marker pose in ``cam`` at ``t`` (None before any frame)."""
        return self.patient.predict(t) if self.patient.initialized else None

    @property
    def T_base_cam(self) -> Array:
        """The current estimate of the camera pose in ``base``."""
        return self.chain.T_base_cam

    def axis(self, t: float, chain: str | None = None) -> Array | None:
        """``T_base_path`` at ``t`` from the control chain (or a diagnostic chain by name)."""
        T = self.T_cam_patient(t)
        if T is None:
            return None
        ch = self.chain if chain is None else self.diagnostics[chain]
        return ch.T_base_path(T)

    def _refresh(self, t: float) -> None:
        T_cp = self.patient.predict(t)
        self._T = self.chain.T_base_path(T_cp)
        R_bc = self.chain.T_base_cam[:3, :3]
        o_cam = T_cp @ self.chain.T_patient_path[:, 3]
        v, w = self.patient.twist(o_cam[:3])
        self._v, self._w = R_bc @ v, R_bc @ w
        self._t_axis = t

    def estimate(self, t: float, q: Array) -> AxisEstimate:
        """The tracked axis at ``t`` (module docstring); call once per control tick, after the
        model's update at ``q`` (the depth estimate uses its tip).  The first call starts the
        monitors afresh (:meth:`start_monitors`): they watch the control loop's frames."""
        if not self._monitoring:
            self.start_monitors()
            self._monitoring = True
            self._last_delivery = t
        new = self.poll(t, q)
        tool_age, patient_age = t - self.tool_time, t - self.patient_time
        if not self.patient.initialized:
            return AxisEstimate(np.eye(4), tool_age, math.inf)
        if new or self._T is None:
            self._refresh(t)
        T = self._T
        if t != self._t_axis:  # between frames: the origin moves on with the jaw's velocity
            T = T.copy()
            T[:3, 3] += self._v * (t - self._t_axis)
        depth = None
        if self.config.depth_noise > 0:
            depth = float(T[:3, 2] @ (self.model.p_tip - T[:3, 3])) + self._noise
        bad = next((m.last for m in (self.camera_monitor, self.tip_monitor) if not m.ok), None)
        return AxisEstimate(
            T, tool_age, patient_age, depth, self._v, self._w,
            self.patient.maneuvering or not self.jerk_monitor.ok,
            bad is None, None if bad is None else bad.message,
            self.overdue(t), self.settled_frames,
        )  # fmt: skip

    def start_monitors(self) -> None:
        """Start the monitors afresh (at the start of the drilling loop: the frames of the
        calibration poses before it are not the loop's)."""
        self.camera_monitor.reregister()
        self.tip_monitor.reset()
        self.jerk_monitor.reset()

    def reregister_camera(self, T_base_cam: Array) -> None:
        """The camera re-registered to the base (a new hand-eye ``T_base_cam``): the camera
        estimate restarts from it, the camera and tip monitors are cleared and the patient
        filter restarts (its state was in the old camera's frame), so the axis must settle
        afresh (:attr:`settled_frames`)."""
        self.chain.restart_camera(T_base_cam)
        T = self.chain.calib.T_base_cam
        self.camera_monitor.reregister(T)
        self.tip_monitor.reset()
        self.jerk_monitor.reset()
        self.patient.reset()
        self.settled_frames = 0
        self._settle.reset()
        self._T = None

    def camera_from_frames(self, frames: Iterable[TrackedFrame]) -> Array:
        """The camera's pose in ``base`` (4×4) from tracked frames of the tool marker with the
        arm at rest — a re-registration of the camera to the base that needs no motion: each
        frame gives ``T_base_flange(q) · T_flange_tool · T_cam_tool⁻¹`` (the hand-eye
        ``T_flange_tool``, which a camera bump leaves as it was); their mean (rotations by
        the SVD of their sum).

        Raises:
            InputError: no frame with a usable tool pose.
        """
        Ts = []
        for fr in frames:
            tool = fr.poses.get(self.tool_role)
            if usable(tool):
                Ts.append(
                    self.chain.camera_from_tool(self.T_base_flange_at(fr.q), tool.T_cam_marker)
                )
        if not Ts:
            raise InputError(field="frames", value=0, expected="frames with a usable tool pose")
        return mean_transform(Ts)


__all__ = [
    "MAX_CLOCK_OFFSET",
    "USABLE",
    "ChainCalibration",
    "PoseFeed",
    "TrackedAxis",
    "TrackedFrame",
    "TrackingConfig",
    "usable",
]
