"""The simulated IR camera's parameters (:class:`SimCameraConfig`): LED emission and optics,
strays, sensor noise and saturation.  Shared by the renderer (:mod:`navigation.sim.camera`),
its spot model (:mod:`navigation.sim.spots`) and its sensor (:mod:`navigation.sim.sensor`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from planning.errors import InputError

#: Read-noise fields per camera of :meth:`SimCameraConfig.realtime`.
REALTIME_NOISE_POOL = 6


@dataclass(frozen=True)
class SimCameraConfig:
    """Sensor, optics and LED model of :class:`SimulatedStereoCamera`.

    Attributes
    ----------
    background: dark level of the image [gray levels].
    read_noise: standard deviation of the Gaussian read noise [gray levels] (0 = none).
    shot_noise: add photon shot noise, ``σ² = signal / electrons_per_level``.
    electrons_per_level: conversion gain of the sensor [e⁻ per gray level].
    saturation: full-scale level; brighter pixels clip here (8-bit: 255).
    optics_sigma_px: blur of the optics alone [px].
    led_radius_m: radius of the LED's emitting area [m] (spot grows as ``f r / Z``).
    led_flux_1m: integrated spot brightness of an LED on axis at 1 m [gray levels · px²].
    emission_half_angle_deg: LEDs are invisible beyond this angle from their normal [deg].
    emission_exponent: brightness falls as ``cos(θ)^exponent`` inside the cone.
    stray_sigma_px: range of the minor-axis σ of stray reflections [px].
    stray_elongation: range of the major/minor axis ratio of stray reflections.
    stray_peak: range of the peak brightness of stray reflections [gray levels].
    stray_point_flux_1m: flux of a reflective 3D point at 1 m (``stray_points_cam``).
    centroid_noise_px: σ [px] per axis of each LED spot centre's displacement, drawn
        independently per image and frame (0 = none; ghost points are not displaced).
    noise_pool: read-noise fields pre-drawn per camera (0 = a fresh field every frame, the
        exact model; ≥ 1 = a random window of one of them, the fast path,
        :mod:`navigation.sim.sensor`).
    """

    background: float = 8.0
    read_noise: float = 1.5
    shot_noise: bool = True
    electrons_per_level: float = 80.0
    saturation: float = 255.0
    optics_sigma_px: float = 0.8
    led_radius_m: float = 0.0008
    led_flux_1m: float = 2200.0
    emission_half_angle_deg: float = 70.0
    emission_exponent: float = 1.0
    stray_sigma_px: tuple[float, float] = (0.8, 1.8)
    stray_elongation: tuple[float, float] = (1.0, 3.0)
    stray_peak: tuple[float, float] = (70.0, 300.0)
    stray_point_flux_1m: float = 1500.0
    centroid_noise_px: float = 0.0
    noise_pool: int = 0

    @classmethod
    def realtime(cls, **changes: Any) -> SimCameraConfig:
        """The closed-loop options of the simulated worlds (freehand and robot): the read
        noise from a pool of :data:`REALTIME_NOISE_POOL` fields; ``changes`` override any
        field."""
        return cls(**{"noise_pool": REALTIME_NOISE_POOL, **changes})

    def __post_init__(self) -> None:
        for name in ("background", "read_noise", "optics_sigma_px", "led_radius_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(field=name, value=v, expected="a finite value ≥ 0")
        for name in ("electrons_per_level", "saturation", "led_flux_1m", "stray_point_flux_1m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError(field=name, value=v, expected="a finite value > 0")
        if not (0.0 < self.emission_half_angle_deg <= 180.0):
            raise InputError(
                field="emission_half_angle_deg",
                value=self.emission_half_angle_deg,
                expected="an angle in (0, 180] [deg]",
            )
        c = self.centroid_noise_px
        if not (isinstance(c, (int, float)) and math.isfinite(c) and 0.0 <= c <= 5.0):
            raise InputError(field="centroid_noise_px", value=c, expected="0–5 px")
        if not (isinstance(self.noise_pool, (int, np.integer)) and self.noise_pool >= 0):
            raise InputError(
                field="noise_pool", value=self.noise_pool, expected="an integer ≥ 0 (fields)"
            )
        if self.optics_sigma_px <= 0 and self.led_radius_m <= 0:
            raise InputError(
                field="optics_sigma_px", value=0.0, expected="> 0 or a positive led_radius_m"
            )
