"""Configuration and results of the geometric identification
(:mod:`navigation.markers.identify`).

:class:`NoiseModel` is the anisotropic triangulation noise of a stereo rig that every
tolerance and gate of the identification follows (paper III.B.2: LED positions come from
triangulation, whose error grows as Z across and Z² along the viewing ray);
:class:`IdentifyConfig` holds those tolerances and gates (SI units); :class:`Verified`
(fitted and gated hypotheses), :data:`Chosen` (the markers picked so far) and
:class:`Claims` are the intermediate results the stages pass each other;
:class:`Identification` is the full result of
:func:`navigation.markers.identify.identifier.identify`.  This is the lowest
module of the package: every other one may import it, it imports none of them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from navigation.markers.pose import MarkerPose
from planning.errors import InputError
from planning.se3 import Array


@dataclass(frozen=True)
class NoiseModel:
    """Triangulation noise of a stereo rig, for tolerances and gates.

    ``σ_lat(Z) = Z·σ_px/f`` across the viewing ray and ``σ_ray(Z) = Z²·√2·σ_px/(f·B)``
    along it (Z = distance from ``rig_center`` [m]); ``led_tolerance_m`` (LED placement
    and centroid bias) is added in quadrature.  Defaults: the simulated Bumblebee2
    (f = 810.8 px, B = 0.12 m, rig centre 0.06 m along +x of ``cam``), 0.1 px centroids.
    """

    focal_px: float = 810.8
    baseline_m: float = 0.12
    centroid_noise_px: float = 0.1
    rig_center: tuple[float, float, float] = (0.06, 0.0, 0.0)
    led_tolerance_m: float = 0.1e-3

    def __post_init__(self) -> None:
        for name in ("focal_px", "baseline_m", "centroid_noise_px"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise InputError(field=f"NoiseModel.{name}", value=v, expected="> 0")
        if not np.isfinite(self.led_tolerance_m) or self.led_tolerance_m < 0:
            raise InputError(
                field="NoiseModel.led_tolerance_m", value=self.led_tolerance_m, expected="≥ 0"
            )

    @classmethod
    def from_rig(cls, rig: object, centroid_noise_px: float = 0.1) -> NoiseModel:
        """Noise model of a ``navigation.vision.camera.StereoRig`` (``left.K``, ``R``, ``T``)."""
        K = np.asarray(rig.left.K, dtype=np.float64)  # type: ignore[attr-defined]
        R = np.asarray(rig.R, dtype=np.float64)  # type: ignore[attr-defined]
        T = np.asarray(rig.T, dtype=np.float64).reshape(3)  # type: ignore[attr-defined]
        right_center = -R.T @ T  # centre of the right camera in cam
        return cls(
            focal_px=float(0.5 * (K[0, 0] + K[1, 1])),
            baseline_m=float(np.linalg.norm(T)),
            centroid_noise_px=centroid_noise_px,
            rig_center=tuple(float(v) for v in 0.5 * right_center),  # type: ignore[arg-type]
        )

    def sigmas(self, points: Array) -> tuple[Array, Array, Array]:
        """Unit viewing rays (K,3) and variances [m²] along (K,) and across (K,) them."""
        v = points - np.asarray(self.rig_center)
        z = np.sqrt(np.einsum("ij,ij->i", v, v))
        rays = v / np.maximum(z, 1e-12)[:, None]
        s_lat = z * self.centroid_noise_px / self.focal_px
        s_ray = z * z * np.sqrt(2.0) * self.centroid_noise_px / (self.focal_px * self.baseline_m)
        tol2 = self.led_tolerance_m**2
        return rays, s_ray**2 + tol2, s_lat**2 + tol2


@dataclass(frozen=True)
class IdentifyConfig:
    """Tolerances of the identification (SI units).

    distance_tol_m: floor of a segment-length tolerance [m] (≈ 1 mm at close range; the
        tolerance grows with the noise model as ``√(floor² + (n_sigma·σ)²)``).
    n_sigma: how many σ of triangulation noise a segment length may be off.
    max_nrms: gate on the fit's normalised RMS residual (residuals divided by the noise
        model's σ per axis; ≈ 1 for a correct fit).  At 0.5 m with 0.1 px it admits a
        metric RMS of ≈ 0.5 mm.
    max_chi / max_chi_3: gate on the largest normalised LED residual (≥ 4 LEDs / 3 LEDs).
    rms_abs_max_m: absolute cap on the metric RMS [m], whatever the noise model says.
    min_leds: fewest LEDs for a pose: 4 by default; 3 allows 3-LED poses (under
        ``max_chi_3``; see :mod:`navigation.markers.identify.identifier` for why that is
        not the default).
    min_facing_cos: LEDs must face the camera: ``n_cam · (−p̂) > min_facing_cos``.
    collinear_ratio: a fit with ``sv[1]/sv[0]`` below this is degenerate (LEDs in a line).
    rms_weight, tie_margin: hypothesis score ``LEDs − rms_weight·nrms/max_nrms``; global
        selections within ``tie_margin`` of the best make a marker ambiguous.
    reassociate: re-associate LEDs to points after the first fit, and refit.
    reject_fragile: refuse poses that hinge on one LED (without it the other LEDs are
        collinear, so a stray point on the circle around that line fits as well as the
        LED).  Off by default: with the default designs that refuses every partial view
        and the full L (see :mod:`navigation.markers.design`, "fragile views").
    max_search_nodes: cap on the global selection search.
    prior_translation_m, prior_speed_m_s: a hypothesis is consistent with a marker's
        :class:`~navigation.markers.identify.prior.PosePrior` when its origin moved at most
        ``prior_translation_m + prior_speed_m_s·age`` [m] ...
    prior_rotation_rad, prior_angular_speed_rad_s: ... and it turned at most
        ``prior_rotation_rad + prior_angular_speed_rad_s·age`` [rad].
    prior_bonus: score bonus [LEDs] of a consistent hypothesis in the global choice.  It
        only breaks ties between hypotheses that all passed the gates (a pose is never
        accepted because it is near the prior); a hypothesis far from its marker's prior
        gets no bonus and must beat its rivals by ``tie_margin`` as without a prior.
    prior_min_leds: fewest LEDs of a hypothesis *consistent with its marker's prior*
        (3 by default: a marker tracked through two lost LEDs, under ``max_chi_3``); an
        inconsistent one, or one without a prior, still needs ``min_leds``.
    """

    noise: NoiseModel = field(default_factory=NoiseModel)
    distance_tol_m: float = 1.0e-3
    n_sigma: float = 4.0
    max_nrms: float = 2.5
    max_chi: float = 4.0
    max_chi_3: float = 3.0
    rms_abs_max_m: float = 2.0e-3
    min_leds: int = 4
    min_facing_cos: float = 0.0
    collinear_ratio: float = 1e-2
    rms_weight: float = 0.5
    tie_margin: float = 0.25
    reassociate: bool = True
    reject_fragile: bool = False
    max_search_nodes: int = 20000
    prior_translation_m: float = 5.0e-3
    prior_speed_m_s: float = 0.5
    prior_rotation_rad: float = float(np.radians(5.0))
    prior_angular_speed_rad_s: float = float(np.radians(180.0))
    prior_bonus: float = 1.0
    prior_min_leds: int = 3

    def __post_init__(self) -> None:
        positive = ("distance_tol_m", "n_sigma", "max_nrms", "max_chi", "max_chi_3")
        for name in (*positive, "rms_abs_max_m"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise InputError(field=f"IdentifyConfig.{name}", value=v, expected="> 0")
        if self.min_leds < 3:
            raise InputError(field="IdentifyConfig.min_leds", value=self.min_leds, expected="≥ 3")
        if self.prior_min_leds < 3:
            raise InputError(
                field="IdentifyConfig.prior_min_leds", value=self.prior_min_leds, expected="≥ 3"
            )
        if not -1.0 <= self.min_facing_cos < 1.0:
            raise InputError(
                field="IdentifyConfig.min_facing_cos",
                value=self.min_facing_cos,
                expected="a cosine in [-1, 1)",
            )
        if self.tie_margin < 0 or self.rms_weight < 0:
            raise InputError(
                field="IdentifyConfig.tie_margin", value=self.tie_margin, expected="≥ 0"
            )
        for name in (
            "prior_translation_m",
            "prior_speed_m_s",
            "prior_rotation_rad",
            "prior_angular_speed_rad_s",
            "prior_bonus",
        ):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise InputError(field=f"IdentifyConfig.{name}", value=v, expected="≥ 0")


class Verified(NamedTuple):
    """Fitted and gated hypotheses, H of them (:mod:`navigation.markers.identify.verify`).

    Attributes:
        hj: (H,) marker index of each hypothesis.
        corr: (H, n_max) point index of each LED, −1 for an LED not used.
        R: (H, 3, 3) rotation of the fitted pose ``T_cam_marker``.
        t: (H, 3) translation of the fitted pose [m].
        rms: (H,) metric RMS residual of the fit [m].
        count: (H,) number of LEDs used.
        score: (H,) score in the global choice (``LEDs − rms_weight·nrms/max_nrms``, plus
            ``prior_bonus`` when consistent with the marker's prior).
        ok: (H,) whether the hypothesis passed every gate.
    """

    hj: Array
    corr: Array
    R: Array
    t: Array
    rms: Array
    count: Array
    score: Array
    ok: Array


#: marker index → (verified batch, row) for a pose, or None for ambiguous
Chosen = dict[int, "tuple[Verified, int] | None"]


class Claims(NamedTuple):
    """Markers claimed before the global choice (the cluster shortcut, stage A).

    Attributes:
        chosen: marker → (verified batch, row) of each claimed marker.
        claimed: (K+1,) bools, the points of the claimed markers (sentinel K never).
    """

    chosen: Chosen
    claimed: Array


class Identification(NamedTuple):
    """Full result of :func:`navigation.markers.identify.identifier.identify`.

    ``poses``: one :class:`MarkerPose` per marker (order of the marker list);
    ``point_index``: per marker, the index into the input points of each LED in
    ``leds_used`` (empty without a pose); ``hypotheses``: number of verified hypotheses.
    """

    poses: list[MarkerPose]
    point_index: list[tuple[int, ...]]
    hypotheses: int


__all__ = ["Chosen", "Claims", "Identification", "IdentifyConfig", "NoiseModel", "Verified"]
