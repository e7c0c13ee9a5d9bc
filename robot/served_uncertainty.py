"""The predicted uncertainty of the tip the robot serves, per camera frame, in the plan's frame.

The controller serves the fused optical tip (:class:`robot.tip_fusion.FusedAxis`): relative to
the patient, the tip it puts on the planned axis is, to first order,

    p_path = T_path_ct · T_ct_patient · T_cam_patient(t)⁻¹ · [T_cam_tool · p_tool,tip]_filtered

(``T_base_cam`` cancels: the correction and the axis both go through it; the kinematics only
carry the tip between frames).  Its error terms, independent to first order, built from the
pieces of :mod:`navigation.guidance.uncertainty` and :mod:`navigation.tracking.pose_covariance`
with what the system knows (its stereo rig, its markers' design, its specifications), never
the truth:

* ``tool`` — the tool-marker pose (:func:`~navigation.tracking.pose_covariance.pose_covariance`
  of its LEDs with the tracker's stereo noise) carried to the tip, times the variance ratio of
  the fusion's low-pass filter over the frames folded in (the exponential filter of
  :class:`~robot.tip_fusion.FusedAxis`, exact for white noise: ``r ← (1 − a)² r + a²``);
  plus (``led_bias``) the markers' LED tolerance, which no filter averages.  The LEDs as
  built are off the design by ``ε`` (fixed); the tracker's fit, weighted for the stereo noise
  (≈ 10× larger along the ray), turns it into a tip error ``b(T) = B(T) ε`` in the tool frame
  that depends on the view ``T``.  The divot calibration and the registration, both made with
  this tool, absorb ``b`` at their views, so what is left while drilling is
  ``R_now (B(T_now) − B(T_reg)) ε`` (the calibration's view taken as the registration's):
  nothing when the tool is seen as it was while digitizing, up to the full sandwich
  covariance when the view has turned.  ``T_reg`` unknown: the full term;
* ``patient`` — the patient-marker pose, reduced by its
  :class:`~navigation.tracking.pose_filter.PoseFilter`'s variance ratio
  (:func:`~navigation.tracking.pose_covariance.scale_about`).  Its LED-tolerance bias is left
  out for the same reason: the patient marker is seen from the same view while digitizing
  and while drilling, so the registration absorbs it;
* ``tip_calibration`` — the divot-calibrated tip offset (covariance in the tool frame: the
  stent's divot tolerance).  The same calibrated tip digitized the fiducials, so a tip error
  ``δ`` shifts the registration too: what is left is ``(R_now − R_reg) δ`` with ``R`` the
  tool's orientation in the patient frame now and while digitizing (``R_reg`` ``None``: a
  separate digitizer, nothing cancels);
* ``registration`` — :func:`~navigation.guidance.uncertainty.registration_covariance` with
  the actual fiducial layout and the FLE of the digitization (the seating specification, the
  window means' jitter, and a CT localisation FLE when one is given);
* ``fusion`` — the correction compares each frame's optical tip with the kinematic tip at the
  joints the robot paired with the frame's time stamp: a camera–robot clock offset ``δ``
  (unknown; the camera is not hardware-synchronised) biases it by ``−δ · v`` with ``v`` the
  tip's velocity, averaged by the same filter — ``clock_sigma² · v̄ v̄ᵀ`` (large during the
  approach, nil while aligned).  While the correction is held in bone
  (``FusedAxis.frozen``) the kinematics carry the tip alone: the arm's deflection under the
  drilling load and the model's error over the travel since the hold are unobserved;
  ``held_sigma`` [m per axis] and ``held_drift`` [m per m travelled] state them
  (specifications of the arm; default 0: the campaign's budget reports the term instead), and
  the deflection under the load the flange's force/torque sensor measures is bounded by
  ``held_compliance`` [m/N], the arm's stated tip compliance: σ = ``held_compliance`` · |F|
  per axis (the deflection is not corrected, only stated).

:class:`ServedTipUncertainty.at` gives a :class:`~navigation.guidance.uncertainty.TipUncertainty`
(its ``contains`` is the 95 % test of the campaign's coverage).  Units: m, rad, s.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from navigation.guidance.uncertainty import TipUncertainty, registration_covariance
from navigation.markers.geometry import MarkerGeometry
from navigation.markers.pose import MarkerPose
from navigation.tracking.pose_covariance import (
    point_covariance,
    point_jacobian,
    pose_covariance,
    scale_about,
    used_leds_cam,
)
from navigation.tracking.pose_refine import RayNoise
from navigation.vision.camera import StereoRig
from planning.errors import InputError
from planning.se3 import Array, as_array, invert
from robot.tip_fusion import FusedAxis
from robot.tracked_axis import USABLE, TrackedAxis

#: The terms of the served tip's covariance, in the order reported.
SERVED_SOURCES = ("tool", "patient", "tip_calibration", "registration", "fusion")


@dataclass(frozen=True)
class ServedUncertaintyConfig:
    """The system's specifications the prediction uses (not the simulator's truth).

    sigma_px: the tracker's centroid noise per image [px].  led_tolerance: per-axis σ [m] of
    the markers' LEDs as built against the design (the maker's figure).  seating_spec:
    per-axis σ [m] of seating the tip in a fiducial bead.  ct_fle: the fiducials' CT
    localisation error, 3-D RMS [m].  divot_tolerance: per-axis σ [m] of the stent's
    calibration divot against its design.  clock_sigma [s]: the camera's time stamps against
    the robot's clock (not hardware-synchronised: a few ms, as the error model's
    ``camera_clock_offset_ms`` states from the same source).  held_sigma [m per axis] /
    held_drift [m per m]: the tip's unobserved error while the fusion holds its correction
    (module docstring); held_compliance [m/N]: the arm's stated tip compliance, with the
    measured load the bound of its deflection while the correction is held.
    led_bias: include the tool marker's LED-tolerance bias (module docstring).
    """

    sigma_px: float = 0.1
    led_tolerance: float = 0.05e-3
    seating_spec: float = 0.10e-3
    ct_fle: float = 0.0
    divot_tolerance: float = 0.05e-3
    clock_sigma: float = 3e-3
    held_sigma: float = 0.0
    held_drift: float = 0.0
    held_compliance: float = 0.0
    led_bias: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sigma_px) and self.sigma_px > 0):
            raise InputError(field="sigma_px", value=self.sigma_px, expected="> 0 px")
        for name in (
            "led_tolerance", "seating_spec", "ct_fle", "divot_tolerance", "clock_sigma",
            "held_sigma", "held_drift", "held_compliance",
        ):  # fmt: skip
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(field=name, value=v, expected="a finite value ≥ 0")


@dataclass(frozen=True)
class RegistrationInputs:
    """What the registration's term needs: the fiducials in ``ct`` (n, 3) [m], the
    digitization's per-point jitter RMS (n,) [m] and frames averaged per point, the tool's
    orientation in the patient frame while digitizing (3×3, or ``None``) and its pose in
    ``cam`` then (4×4, or ``None``: the LED bias's view); ``common_ct``: covariance (3×3,
    ``ct``) [m²] of an error every fiducial shares (the stent's stated reseating), or ``None``."""

    fiducials_ct: Array
    jitter_rms: Array
    frames: int
    R_patient_tool: Array | None = None
    T_cam_tool: Array | None = None
    common_ct: Array | None = None

    def fle_rms(self, config: ServedUncertaintyConfig) -> float:
        """3-D RMS FLE [m]: the seating spec, the window means' jitter, the CT's."""
        j = np.asarray(self.jitter_rms, dtype=float)
        jitter2 = float(np.mean(j * j)) / max(int(self.frames), 1) if len(j) else 0.0
        return math.sqrt(3.0 * config.seating_spec**2 + jitter2 + config.ct_fle**2)


class FusionFilterState:
    """The fusion's exponential filter replayed over its folded frames (``FusedAxis.history``,
    incrementally): the variance ratio it leaves of a frame's white noise (``ratio``) and the
    same filter's mean of the kinematic tip's velocity [m/s, base] at the frames
    (``velocity``), what an error of the frames' time stamps biases the correction by."""

    def __init__(self) -> None:
        self.ratio = math.inf
        self.velocity = np.zeros(3)
        self._seen = 0
        self._t: float | None = None
        self._p: Array | None = None

    def update(self, fused: FusedAxis) -> FusionFilterState:
        """Fold the frames of ``fused.history`` not seen yet; returns ``self``."""
        hist = fused.history
        off = getattr(fused, "history_offset", 0)  # frames the fusion no longer keeps
        period = fused.tracked.feed.period
        for h in hist[max(self._seen - off, 0) :]:
            if not h.used:
                continue
            if self._t is None:
                self.ratio = 1.0
            else:
                gap = max(h.t - self._t, 0.0)
                dt = min(gap, period)  # the fusion's own step (FusedAxis._fold)
                a = 1.0 - math.exp(-dt / fused.config.tau)
                self.ratio = (1.0 - a) ** 2 * self.ratio + a * a
                if gap > 0:
                    v = (np.asarray(h.p_kinematic) - self._p) / gap
                    self.velocity = self.velocity + a * (v - self.velocity)
            self._t, self._p = h.t, np.asarray(h.p_kinematic, dtype=float)
        self._seen = off + len(hist)
        return self


def _ema_ratio(fused: FusedAxis) -> float:
    """Variance ratio of the fusion's exponential filter over the frames it folded in."""
    return FusionFilterState().update(fused).ratio


class ServedTipUncertainty:
    """Per-frame covariance of the served tip in ``path`` (module docstring).

    Args:
        tracked: the tracked axis (its frames, patient filter, calibrated chain).
        fused: the fused axis the controller is given (its calibrated tip, filter, hold).
        markers: role (``tool``, ``patient``) → the marker's design geometry.
        rig: the stereo rig the tracker was given.
        registration: :class:`RegistrationInputs`.
        cov_tip: covariance (3×3, tool frame) [m²] of the calibrated tip offset (default: the
            divot tolerance, isotropic).
        config: the specifications.
    """

    def __init__(
        self,
        tracked: TrackedAxis,
        fused: FusedAxis,
        markers: Mapping[str, MarkerGeometry],
        rig: StereoRig,
        registration: RegistrationInputs,
        *,
        cov_tip: Array | None = None,
        config: ServedUncertaintyConfig | None = None,
    ) -> None:
        for role in ("tool", "patient"):
            if not isinstance(markers.get(role), MarkerGeometry):
                raise InputError(
                    field=f"markers[{role!r}]", value=markers.get(role), expected="a MarkerGeometry"
                )
        self.tracked, self.fused = tracked, fused
        self.markers = dict(markers)
        self.config = c = config or ServedUncertaintyConfig()
        self.registration = registration
        self.fle = registration.fle_rms(c)
        self.cov_tip = (
            c.divot_tolerance**2 * np.eye(3)
            if cov_tip is None
            else as_array(cov_tip, (3, 3), "cov_tip")
        )
        self.noise = RayNoise(rig, c.sigma_px)
        self._p_hold: Array | None = None  # the kinematic tip when the hold began
        self.filter = FusionFilterState()
        self._B_reg: Array | None = None  # the tip-bias map at the registration's view
        self._last_tool: MarkerPose | None = None  # the latest usable poses
        self._last_patient: MarkerPose | None = None

    def _pose_cov(self, role: str, pose: MarkerPose, systematic: bool) -> tuple[Array, Array]:
        """The pose's noise covariance and the LED tolerance's systematic part (6×6)."""
        leds = used_leds_cam(pose, self.markers[role])
        W = self.noise.weights(leds)
        cov = pose_covariance(leds, W)
        if not systematic or self.config.led_tolerance <= 0:
            return cov, np.zeros((6, 6))
        s2 = self.config.led_tolerance**2
        return cov, pose_covariance(leds, W, np.repeat(np.eye(3)[None] * s2, len(leds), 0))

    def tip_bias_map(self, T_cam_tool: Array, T_tool_tip: Array) -> Array:
        """``B`` (3 × 3n): the tip's error in the tool frame per unit offset of each design LED
        (marker frame) for the tracker's noise-weighted fit at the pose ``T_cam_tool``."""
        T = np.asarray(T_cam_tool, dtype=float)
        R = T[:3, :3]
        m = self.markers["tool"].leds
        leds = m @ R.T + T[:3, 3]
        W = self.noise.weights(leds)
        H = np.zeros((6, 6))
        G = np.zeros((6, 3 * len(m)))
        for i, (p, Wi) in enumerate(zip(leds, W)):
            J = point_jacobian(p)
            H += J.T @ Wi @ J
            G[:, 3 * i : 3 * i + 3] = J.T @ Wi @ R
        tip = (T @ np.asarray(T_tool_tip, dtype=float))[:3, 3]
        return R.T @ point_jacobian(tip) @ np.linalg.solve(H, G)

    def _led_bias(self, T_cam_tool: Array, R_path_tool: Array) -> Array:
        """The tool's LED-tolerance term in ``path`` (module docstring)."""
        s = self.config.led_tolerance
        if not self.config.led_bias or s <= 0:
            return np.zeros((3, 3))
        B = self.tip_bias_map(T_cam_tool, self.fused.T_tool_tip)
        T_reg = self.registration.T_cam_tool
        if T_reg is not None:
            if self._B_reg is None:
                self._B_reg = self.tip_bias_map(T_reg, self.fused.T_tool_tip)
            B = B - self._B_reg
        M = R_path_tool @ B
        return s * s * (M @ M.T)

    def at(
        self, t: float, p_kinematic: Array | None = None, load: float = 0.0
    ) -> TipUncertainty | None:
        """The served tip's uncertainty at ``t`` [s] (``None`` before the fusion has a tool
        frame and the patient filter a pose).  ``p_kinematic``: the model's tip [m, base] now
        (for the travel since a hold); ``load``: the force [N] the flange's sensor measures on
        the bur now (its magnitude; 0 without a sensor)."""
        tr, fu = self.tracked, self.fused
        fr = tr.last_frame
        T_cp = tr.T_cam_patient(t)
        if fr is None or T_cp is None or not fu.initialized:
            return None
        tool = fr.poses.get(tr.tool_role)
        pat = fr.poses.get(tr.patient_role)
        if tool is None or tool.status not in USABLE or tool.T_cam_marker is None:
            tool = self._last_tool
        else:
            self._last_tool = tool
        if pat is None or pat.status not in USABLE or pat.T_cam_marker is None:
            pat = self._last_patient
        else:
            self._last_patient = pat
        if tool is None or pat is None:
            return None
        calib = tr.chain.calib
        T_ct_pat = calib.T_ct_patient
        R_path_ct = calib.T_ct_path[:3, :3].T
        tip_cam = (np.asarray(tool.T_cam_marker) @ fu.T_tool_tip)[:3, 3]
        R_pat_cam = T_cp[:3, :3].T
        R_path_cam = R_path_ct @ T_ct_pat[:3, :3] @ R_pat_cam
        # tool: the fusion's filter on the noise (its LED bias below)
        noise, _ = self._pose_cov("tool", tool, systematic=False)
        ratio = self.filter.update(fu).ratio
        in_cam = {"tool": ratio * point_covariance(noise, tip_cam)}
        # patient: its filter's ratio about the filter's point
        noise, _ = self._pose_cov("patient", pat, systematic=False)
        f = tr.patient
        c = T_cp[:3, :3] @ f.point + T_cp[:3, 3]
        ray = c / np.linalg.norm(c)
        if tr.noise is not None:
            ray = tr.noise(c)[0]
        noise = scale_about(noise, c, ray, f.variance_ratio(t))
        in_cam["patient"] = point_covariance(noise, tip_cam)
        sources = {k: R_path_cam @ v @ R_path_cam.T for k, v in in_cam.items()}
        R_path_tool = R_path_cam @ np.asarray(tool.T_cam_marker)[:3, :3]
        sources["tool"] = sources["tool"] + self._led_bias(tool.T_cam_marker, R_path_tool)
        # tip calibration, less what the registration shares with it
        R_pt = R_pat_cam @ np.asarray(tool.T_cam_marker)[:3, :3]
        R_reg = self.registration.R_patient_tool
        D = R_pt if R_reg is None else R_pt - np.asarray(R_reg, dtype=float)
        R_path_pat = R_path_ct @ T_ct_pat[:3, :3]
        M = R_path_pat @ D
        sources["tip_calibration"] = M @ self.cov_tip @ M.T
        tip_ct = (T_ct_pat @ invert(T_cp) @ np.append(tip_cam, 1.0))[:3]
        reg = registration_covariance(
            self.registration.fiducials_ct, tip_ct, self.fle, self.registration.common_ct
        )
        sources["registration"] = R_path_ct @ reg @ R_path_ct.T
        v = R_path_cam @ tr.T_base_cam[:3, :3].T @ self.filter.velocity  # in path
        clock = self.config.clock_sigma**2 * np.outer(v, v)
        sources["fusion"] = clock + self._held(p_kinematic, load)
        cov = sum(sources.values(), np.zeros((3, 3)))
        return TipUncertainty(0.5 * (cov + cov.T), sources)

    def _held(self, p_kinematic: Array | None, load: float = 0.0) -> Array:
        """The fusion's own term while its correction is held (module docstring)."""
        c = self.config
        if not self.fused.frozen:
            self._p_hold = None
            return np.zeros((3, 3))
        if self._p_hold is None and p_kinematic is not None:
            self._p_hold = np.asarray(p_kinematic, dtype=float).copy()
        travel = 0.0
        if self._p_hold is not None and p_kinematic is not None:
            travel = float(np.linalg.norm(np.asarray(p_kinematic) - self._p_hold))
        s = c.held_sigma + c.held_drift * travel
        d = c.held_compliance * abs(float(load))  # the unobserved deflection's bound
        return (s * s + d * d) * np.eye(3)


__all__ = [
    "SERVED_SOURCES",
    "RegistrationInputs",
    "ServedTipUncertainty",
    "ServedUncertaintyConfig",
]
