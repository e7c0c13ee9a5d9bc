"""The mounting of a marker chosen for the site: the tilt about its column that gives the
smallest predicted tip error at the site for the camera that tracks it.

West & Maurer's tip error (:mod:`navigation.markers.tip_error`) takes the LED noise isotropic; a
stereo camera localises an LED about ``2Z/B`` times worse along its ray than across it.  A
planar marker mounted face-on turns about an axis in its plane (the L's column, fixed by one foot
LED 20 mm away) by moving LEDs *along the ray*, the badly measured direction, and a site ~0.1 m
off that column sees the rotation times its lever.  Tilting the marker about that column turns
part of the motion across the ray.  :func:`mounting_tip_error` is the first-order tip error of
the West–Maurer form with the camera's anisotropic noise (the information-weighted rigid fit of
:func:`navigation.tracking.pose_covariance.pose_covariance` with the stereo noise of
:class:`navigation.tracking.pose_refine.RayNoise`, plus the markers' LED tolerance when given)
carried to the site; :func:`choose_mounting` evaluates it over the tilts a mount allows (the
LEDs must still face the camera: within ``max_tilt`` of face-on) and keeps the smallest.
Units: m, rad.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from navigation.markers.geometry import MarkerGeometry
from navigation.tracking.pose_covariance import point_covariance, pose_covariance
from navigation.tracking.pose_refine import RayNoise
from navigation.vision.camera import StereoRig
from planning import se3
from planning.errors import InputError
from planning.se3 import Array


class Mounting(NamedTuple):
    """A chosen mounting: ``tilt`` [rad] about ``axis`` (marker frame, through the LED
    centroid), the marker's pose ``T_cam_marker`` so mounted, its predicted RMS tip error at
    the site ``tip_error`` [m] and the face-on one's ``face_on_error`` [m]."""

    tilt: float
    axis: Array
    T_cam_marker: Array
    tip_error: float
    face_on_error: float


def column_axis(marker: MarkerGeometry) -> Array:
    """The marker's longest in-plane principal direction (the L's column), marker frame."""
    q = marker.leds - marker.leds.mean(axis=0)
    return np.linalg.svd(q)[2][0]


def tilted(T_cam_marker: ArrayLike, marker: MarkerGeometry, axis: ArrayLike, tilt: float) -> Array:
    """``T_cam_marker`` turned by ``tilt`` [rad] about ``axis`` (marker frame) through the
    LED centroid."""
    T = se3.validate_transform(T_cam_marker, "T_cam_marker")
    a = se3.as_array(axis, (3,), "axis")
    c = marker.leds.mean(axis=0)
    turn = se3.from_rotvec(a / np.linalg.norm(a) * float(tilt))
    turn[:3, 3] = c - turn[:3, :3] @ c
    return T @ turn


def mounting_tip_error(
    marker: MarkerGeometry,
    T_cam_marker: ArrayLike,
    site_cam: ArrayLike,
    rig: StereoRig,
    sigma_px: float,
    led_tolerance: float = 0.0,
) -> float:
    """Predicted RMS error [m] at ``site_cam`` [m, cam] of the frame of ``marker`` at
    ``T_cam_marker``, tracked by ``rig`` with centroid noise ``sigma_px`` [px] per image and
    LEDs built to ``led_tolerance`` [m per axis] (module docstring)."""
    T = se3.validate_transform(T_cam_marker, "T_cam_marker")
    site = se3.as_array(site_cam, (3,), "site_cam")
    if not (math.isfinite(led_tolerance) and led_tolerance >= 0):
        raise InputError(field="led_tolerance", value=led_tolerance, expected="≥ 0 m")
    leds = se3.apply(T, marker.leds)
    noise = RayNoise(rig, sigma_px)
    W = noise.weights(leds)
    cov = pose_covariance(leds, W)
    if led_tolerance > 0:
        C = np.repeat(np.eye(3)[None] * led_tolerance**2, len(leds), axis=0)
        cov = cov + pose_covariance(leds, W, C)
    return math.sqrt(max(float(np.trace(point_covariance(cov, site))), 0.0))


def choose_mounting(
    marker: MarkerGeometry,
    T_cam_face_on: ArrayLike,
    site_cam: ArrayLike,
    rig: StereoRig,
    sigma_px: float,
    *,
    axis: ArrayLike | None = None,
    max_tilt: float = math.radians(45.0),
    step: float = math.radians(5.0),
    led_tolerance: float = 0.0,
) -> Mounting:
    """The tilt about ``axis`` (default :func:`column_axis`) within ±``max_tilt`` [rad], in
    steps of ``step`` [rad], of the face-on mounting ``T_cam_face_on`` with the smallest
    :func:`mounting_tip_error` at ``site_cam``.  Raises :class:`InputError` for a tilt range
    outside 0–80°, a non-positive step or a zero axis."""
    if not (math.isfinite(max_tilt) and 0.0 <= max_tilt <= math.radians(80.0)):
        raise InputError(field="max_tilt", value=max_tilt, expected="0–80° in rad")
    if not (math.isfinite(step) and step > 0.0):
        raise InputError(field="step", value=step, expected="> 0 rad")
    a = column_axis(marker) if axis is None else se3.as_array(axis, (3,), "axis")
    n = float(np.linalg.norm(a))
    if not (math.isfinite(n) and n > 1e-12):
        raise InputError(field="axis", value=a.tolist(), expected="a non-zero direction")
    a = a / n
    k = math.floor(max_tilt / step + 1e-9)
    best: tuple[float, float, Array] | None = None
    face_on = math.inf
    for tilt in step * np.arange(-k, k + 1):
        T = tilted(T_cam_face_on, marker, a, float(tilt))
        err = mounting_tip_error(marker, T, site_cam, rig, sigma_px, led_tolerance)
        if tilt == 0.0:
            face_on = err
        if best is None or err < best[1] - 1e-12:
            best = (float(tilt), err, T)
    assert best is not None
    return Mounting(best[0], a, best[2], best[1], face_on)


def mounting_at_offset(
    marker: MarkerGeometry, rig: StereoRig, distance: float, offset: float, sigma_px: float,
    led_tolerance: float = 0.0,
) -> Mounting:  # fmt: skip
    """:func:`choose_mounting` for ``marker`` face-on on the left camera's optical axis at
    ``distance`` [m] and a site ``offset`` [m] from its LED centroid across its column, in
    its plane (the L's foot direction: where the column's rotation has its full lever)."""
    for name, v in (("distance", distance), ("offset", offset)):
        if not (math.isfinite(v) and v > 0):
            raise InputError(field=name, value=v, expected="> 0 m")
    c = marker.leds.mean(axis=0)
    T = se3.frame_from_z((0.0, 0.0, -1.0), (0.0, 0.0, distance), (1.0, 0.0, 0.0))
    T[:3, 3] -= T[:3, :3] @ c  # the LED centroid on the axis
    across = np.linalg.svd(marker.leds - c)[2][1]
    site = se3.apply(T, c + offset * across)
    return choose_mounting(marker, T, site, rig, sigma_px, led_tolerance=led_tolerance)


__all__ = [
    "Mounting",
    "choose_mounting",
    "column_axis",
    "mounting_at_offset",
    "mounting_tip_error",
    "tilted",
]
