"""One navigation frame as the display shows it: filtered marker poses, guidance, uncertainty.

:class:`Navigator` is built once for a calibrated chain and then updated with every frame's
patient and tool :class:`~navigation.markers.pose.MarkerPose`:

1. each marker with a :class:`MarkerFilter` goes through a
   :class:`~navigation.tracking.pose_filter.PoseFilter` — a constant-velocity α-β filter on
   the LED centroid (a smaller gain along the camera ray, where the stereo noise is ≈ 2Z/B
   times larger) and a slow one on the orientation.  A patient moves slowly (drift and
   breathing of tenths of a millimetre; it hardly rotates), so its marker is filtered hard:
   the rotation noise of a 5-LED marker (≈ 1° per frame about its long axis for the L seen
   face-on) times the lever arm to the drill site is the largest error of the raw display.
   A drill moves fast, so by default its marker is not filtered.  The filter's lag is the
   price: :attr:`MarkerFilter.acceleration_lag` gives its steady error per unit
   acceleration, and a manoeuvre detector follows a jerk within a few frames;
2. :class:`~navigation.guidance.guide.Guide` computes eq. 1 and the figures from the
   filtered poses;
3. :func:`~navigation.guidance.uncertainty.tip_uncertainty` propagates each marker's pose
   covariance (from its LEDs and the stereo noise, reduced by its filter, plus the errors
   no filter averages: the LEDs as built and the spot centroids' bias), the tip
   calibration and the registration to the tip in ``path``.

The centroid bias (:data:`CENTROID_BIAS_PX`) is the pixel-locking of a thresholded,
intensity-weighted spot centroid: a spot at a given sub-pixel position is found the same
few hundredths of a pixel off every frame, so a marker held still has a pose error that is
constant in time — invisible in the frame-to-frame scatter, not reduced by a filter — and
that changes once the marker has moved by about a pixel (0.7 mm at 0.55 m).
:func:`centroid_bias_covariance` carries it to the pose.  The patient marker's bias enters
twice, independently: here, at display, and in the registration's shared error, at
digitizing (:mod:`navigation.sim.calibration`).  With the jaw moving by less than a pixel
between the two the biases are positively correlated and partly cancel in eq. 1, so the
sum is an upper bound: conservative (the freehand campaign's frame coverage rises toward 1
with it), not a calibrated figure.

Units: m, rad, s.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from navigation.guidance.chain import TransformChain
from navigation.guidance.guide import Guidance, Guide
from navigation.guidance.uncertainty import TipUncertainty, tip_uncertainty
from navigation.markers.geometry import MarkerGeometry
from navigation.markers.pose import MarkerPose
from navigation.tracking.pose_covariance import (
    marker_pose_covariance,
    pose_covariance,
    scale_about,
    used_leds_cam,
)
from navigation.tracking.pose_filter import PoseFilter, benedict_bordner
from navigation.tracking.pose_refine import RayNoise
from navigation.vision.camera import StereoRig
from planning import se3
from planning.errors import InputError
from planning.se3 import Array, as_array

ROLES = ("patient", "tool")

#: Per-axis σ [px] of a spot centroid's bias at a fixed sub-pixel position in each image
#: (pixel-locking; module docstring).  Source: the simulated camera and the tracker's spot
#: detector measured over random sub-pixel positions of the markers at the working distance
#: (``python -m navigation.sim.centroid_bias``: 0.0075 px per axis over the three markers'
#: spots, 0.009 px over the face-on patient marker's, spots of σ ≈ 1.4 px, threshold 30;
#: it tilts that marker by 0.14° RMS about its short side), rounded up; a real camera's is
#: measured the same way, its spots held still.
CENTROID_BIAS_PX = 0.01


def centroid_bias_covariance(leds_cam: Array, fit_weights: Array, bias: RayNoise) -> Array:
    """Pose covariance (6×6, ``(δθ, δt)`` in ``cam``) of a marker fitted with the
    information matrices ``fit_weights`` (n, 3, 3) to its LEDs ``leds_cam`` (n, 3) [m] when
    every spot centroid is off by the bias of ``bias`` (its σ per axis per image):
    :func:`~navigation.tracking.pose_covariance.pose_covariance`'s sandwich."""
    return pose_covariance(leds_cam, fit_weights, np.linalg.inv(bias.weights(leds_cam)))


@dataclass(frozen=True)
class MarkerFilter:
    """Gains of one marker's :class:`~navigation.tracking.pose_filter.PoseFilter`.

    alpha_translation / alpha_ray: steady gains of the LED centroid across / along the ray.
    alpha_rotation: steady gain of the orientation.
    maneuver_threshold: normalised innovation [σ] that flags a jerk (0 = never);
    maneuver_alpha: the translation gain while it lasts.  max_gap [s]: restart after it.
    Defaults: the patient marker of robot mode (``robot.tracked_axis.TrackingConfig``).
    """

    alpha_translation: float = 0.2
    alpha_ray: float = 0.1
    alpha_rotation: float = 0.005
    maneuver_threshold: float = 4.0
    maneuver_alpha: float = 0.6
    max_gap: float = 0.5

    def build(self, marker: MarkerGeometry) -> PoseFilter:
        """A filter for ``marker`` about its LED centroid."""
        return PoseFilter(
            self.alpha_translation, self.alpha_rotation, marker.leds.mean(axis=0),
            self.maneuver_threshold, self.maneuver_alpha, self.max_gap, self.alpha_ray,
        )  # fmt: skip

    def acceleration_lag(self, frame_period: float) -> tuple[float, float]:
        """Steady error per unit acceleration, ``(translation [m per m/s²], rotation [rad per
        rad/s²])`` = ``T²(1 − α)/β`` at the lateral and rotation gains (Kalata 1984)."""
        T2 = frame_period * frame_period
        out = []
        for a in (self.alpha_translation, self.alpha_rotation):
            out.append(T2 * (1.0 - a) / benedict_bordner(a))
        return out[0], out[1]


class NavigationFrame(NamedTuple):
    """What the display shows for one frame.

    guidance: status, figures and ``T_path_tip`` from the filtered poses.
    uncertainty: the tip's predicted uncertainty in ``path`` (None without guidance or
    without an uncertainty model).  poses: role → the (filtered) pose used.
    """

    guidance: Guidance
    uncertainty: TipUncertainty | None
    poses: Mapping[str, MarkerPose]


@dataclass(frozen=True)
class UncertaintyInputs:
    """What the uncertainty of eq. 1 needs besides the poses.

    fiducials_ct: the registration's fiducials in ``ct`` (n, 3) [m].
    fle_rms: their independent localisation error, 3-D RMS [m] (CT and digitization).
    cov_tip: covariance (3×3) of the calibrated tip offset in the tool frame [m²].
    common_ct: covariance (3×3) of a translation shared by all fiducials (the digitizer's
    tip error) [m²], or None.
    sigma_px: the tracker's centroid noise per image [px].
    led_tolerance: per-axis σ [m] of each LED's position as built against the design (the
    marker maker's tolerance): a systematic pose error the filters cannot average.
    centroid_bias_px: per-axis σ [px] of each spot centroid's bias in each image
    (:data:`CENTROID_BIAS_PX`, the default): the other error a filter cannot average.
    """

    fiducials_ct: Array
    fle_rms: float
    cov_tip: Array
    common_ct: Array | None = None
    sigma_px: float = 0.1
    led_tolerance: float = 0.0
    centroid_bias_px: float = CENTROID_BIAS_PX

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "fiducials_ct", as_array(self.fiducials_ct, (None, 3), "fiducials_ct")
        )
        object.__setattr__(self, "cov_tip", as_array(self.cov_tip, (3, 3), "cov_tip"))
        if not (math.isfinite(self.fle_rms) and self.fle_rms >= 0):
            raise InputError(field="fle_rms", value=self.fle_rms, expected="a finite FLE ≥ 0 m")
        if not (math.isfinite(self.led_tolerance) and self.led_tolerance >= 0):
            raise InputError(
                field="led_tolerance", value=self.led_tolerance, expected="a finite σ ≥ 0 m"
            )
        if not (math.isfinite(self.sigma_px) and self.sigma_px > 0):
            raise InputError(field="sigma_px", value=self.sigma_px, expected="> 0 px")
        b = self.centroid_bias_px
        if not (math.isfinite(b) and 0.0 <= b <= 1.0):
            raise InputError(field="centroid_bias_px", value=b, expected="0–1 px")


class Navigator:
    """Per-frame filtered guidance with its uncertainty (module docstring).

    Args:
        chain: the calibrated constants of eq. 1.
        planned_depth: entry → apex [m].
        markers: role (``patient``, ``tool``) → its marker geometry.
        rig: the stereo rig the poses come from (for the noise model).
        filters: role → :class:`MarkerFilter` (a role without one is not filtered).
        uncertainty: what :func:`tip_uncertainty` needs, or None for no uncertainty.
        max_age: largest pose age [s] for valid guidance.
    """

    def __init__(
        self,
        chain: TransformChain,
        planned_depth: float,
        markers: Mapping[str, MarkerGeometry],
        rig: StereoRig,
        *,
        filters: Mapping[str, MarkerFilter] | None = None,
        uncertainty: UncertaintyInputs | None = None,
        max_age: float = 0.05,
    ) -> None:
        for role in ROLES:
            if not isinstance(markers.get(role), MarkerGeometry):
                raise InputError(
                    field=f"markers[{role!r}]", value=markers.get(role), expected="a MarkerGeometry"
                )
        filters = dict(filters or {})
        unknown = set(filters) - set(ROLES)
        if unknown:
            raise InputError(field="filters", value=sorted(unknown), expected=" / ".join(ROLES))
        self.chain = chain
        self._T_path_ct = se3.invert(chain.T_ct_path)
        self.guide = Guide(chain, planned_depth, max_age=max_age)
        self.markers = dict(markers)
        self.filters = {r: f.build(self.markers[r]) for r, f in filters.items()}
        self.inputs = uncertainty
        sigma = uncertainty.sigma_px if uncertainty is not None else 0.1
        tol = uncertainty.led_tolerance if uncertainty is not None else 0.0
        self.noise = RayNoise(rig, sigma)  # the LEDs' random error
        self.fit_noise = RayNoise(rig, sigma, tolerance=tol)  # the tracker's refit weights
        self._centroid_noise = {r: RayNoise(rig, sigma, self.markers[r].n_leds) for r in ROLES}
        bias = uncertainty.centroid_bias_px if uncertainty is not None else 0.0
        self.bias_noise = RayNoise(rig, bias) if bias > 0 else None  # the centroids' bias

    def reset(self) -> None:
        """Forget the filters' history (a new sequence)."""
        for f in self.filters.values():
            f.reset()

    def _filtered(self, role: str, pose: MarkerPose) -> MarkerPose:
        f = self.filters.get(role)
        if f is None or not pose.has_pose:
            return pose
        T = np.asarray(pose.T_cam_marker, dtype=float)
        c = T[:3, :3] @ f.point + T[:3, 3]
        ray, sigma = self._centroid_noise[role](c)
        f.update(T, pose.timestamp, ray, sigma)
        return dataclasses.replace(pose, T_cam_marker=f.predict(pose.timestamp))

    def _cov(self, role: str, raw: MarkerPose, used: MarkerPose) -> Array:
        s = self.inputs.led_tolerance if self.inputs is not None else 0.0
        leds = used_leds_cam(raw, self.markers[role])
        W = self.fit_noise.weights(leds)  # the tracker's refit weights
        if s > 0:
            # the tracker's refit weighs for noise + tolerance; the noise part averages out in
            # a filter, the manufacturing part is the same in every frame of a view
            cov = pose_covariance(leds, W, np.linalg.inv(self.noise.weights(leds)))
            sys = pose_covariance(leds, W, np.repeat(np.eye(3)[None] * s**2, len(leds), 0))
        else:
            cov = marker_pose_covariance(raw, self.markers[role], self.noise)
            sys = np.zeros((6, 6))
        if self.bias_noise is not None:  # the same in every frame while the marker holds still
            sys = sys + centroid_bias_covariance(leds, W, self.bias_noise)
        f = self.filters.get(role)
        if f is not None:
            T = np.asarray(used.T_cam_marker, dtype=float)
            c = T[:3, :3] @ f.point + T[:3, 3]
            ray, _ = self._centroid_noise[role](c)
            cov = scale_about(cov, c, ray, f.variance_ratio())
        return cov + sys

    def update(self, patient: MarkerPose, tool: MarkerPose, now: float) -> NavigationFrame:
        """The frame shown at ``now`` [s] for this frame's raw marker poses."""
        poses = {
            "patient": self._filtered("patient", patient),
            "tool": self._filtered("tool", tool),
        }
        g = self.guide.update(poses["patient"], poses["tool"], now)
        unc = None
        if self.inputs is not None and g.T_path_tip is not None:
            unc = self.uncertainty(poses, {"patient": patient, "tool": tool})
        return NavigationFrame(g, unc, poses)

    def uncertainty(
        self, used: Mapping[str, MarkerPose], raw: Mapping[str, MarkerPose] | None = None
    ) -> TipUncertainty:
        """The tip's uncertainty for the poses ``used`` (filtered), whose covariances come
        from the ``raw`` poses' LEDs (default: ``used``)."""
        if self.inputs is None:
            raise InputError(field="uncertainty", value=None, expected="UncertaintyInputs")
        raw = raw or used
        c = self.chain
        return tip_uncertainty(
            used["patient"].T_cam_marker, used["tool"].T_cam_marker, c.T_tool_tip,
            self._T_path_ct, c.T_ct_patient,
            cov_tool=self._cov("tool", raw["tool"], used["tool"]),
            cov_patient=self._cov("patient", raw["patient"], used["patient"]),
            cov_tip=self.inputs.cov_tip, fiducials_ct=self.inputs.fiducials_ct,
            fle_rms=self.inputs.fle_rms, common_ct=self.inputs.common_ct,
        )  # fmt: skip


__all__ = [
    "CENTROID_BIAS_PX",
    "MarkerFilter",
    "NavigationFrame",
    "Navigator",
    "UncertaintyInputs",
    "centroid_bias_covariance",
]
