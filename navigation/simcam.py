"""Simulated IR stereo camera: the embedded default input of the tracker.

Renders the left/right 8-bit images a stereo IR camera (the Bumblebee2 of paper III.B)
would take of active LED markers:

* each LED is a blurred spot, a Gaussian of ``σ² = σ_optics² + (f r_led / Z)²`` [px]
  (the LED's apparent size shrinks with distance; ≈ 1–3 px over 0.25–1 m), integrated
  over each pixel's area, with a flux ``∝ cos(θ)^p / range²`` (``θ`` = angle between the
  LED's normal and the direction to the camera);
* LEDs emit in a cone (half-angle ``emission_half_angle_deg``): an LED facing away from a
  camera is not drawn in that camera's image;
* a background level, Gaussian read noise and optional shot noise, 8-bit quantisation
  and saturation at 255;
* optional stray reflections (random, possibly elongated spots independently per image,
  or reflective 3D points seen by both cameras) and occlusion of chosen LEDs.

Spots are drawn only in a small window around each centre, all spots at once
(vectorised), so a frame costs a few milliseconds.  Everything is seeded
(:class:`numpy.random.Generator`), hence deterministic.

Also renders chessboard pairs for the stereo calibration (:meth:`render_chessboard`,
drawn by :mod:`navigation.simboard`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import ArrayLike
from scipy.special import ndtr

from navigation.camera import PinholeCamera, StereoRig
from navigation.frames import FrameSource, StereoFrame
from navigation.simboard import board_image, chessboard_poses, pixel_rays
from planning.errors import InputError, ShapeError
from planning.se3 import Array, as_array, validate_transform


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
        if self.optics_sigma_px <= 0 and self.led_radius_m <= 0:
            raise InputError(
                field="optics_sigma_px", value=0.0, expected="> 0 or a positive led_radius_m"
            )


class SpotProjection(NamedTuple):
    """Where the LEDs image, without rendering (``render_points``).

    left_px, right_px: (N, 2) spot centres [px] (distorted pixels; NaN where not visible).
    visible_left, visible_right: (N,) drawn in that image (in front, in the image, facing
    the camera, not occluded).
    sigma_left, sigma_right: (N,) spot σ [px].
    """

    left_px: Array
    right_px: Array
    visible_left: np.ndarray
    visible_right: np.ndarray
    sigma_left: Array
    sigma_right: Array


def _points(value: ArrayLike, name: str) -> Array:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 2 and arr.shape[0] == 0:
        return np.zeros((0, 3))
    return as_array(arr, (None, 3), name)


class SimulatedStereoCamera:
    """A seeded simulated stereo IR camera for a :class:`~navigation.camera.StereoRig`."""

    def __init__(
        self, rig: StereoRig, config: SimCameraConfig | None = None, seed: int = 0
    ) -> None:
        if not isinstance(rig, StereoRig):
            raise InputError(field="rig", value=type(rig).__name__, expected="a StereoRig")
        self.rig = rig
        self.config = config or SimCameraConfig()
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self._rays: dict[str, Array] = {}
        self._frames = 0

    # --- LED geometry --------------------------------------------------------------------

    def _camera_view(
        self, side: str, leds: Array, normals: Array | None, hidden: np.ndarray
    ) -> tuple[Array, np.ndarray, Array, Array]:
        """(px, drawn, sigma, flux) of the LEDs in camera ``side``.

        ``drawn``: in front, facing the camera, not hidden, and the spot (±3σ) overlaps
        the image.
        """
        cfg = self.config
        rig = self.rig
        cam = rig.left if side == "left" else rig.right
        if side == "left":
            p = leds
            n = normals
        else:
            p = leds @ rig.R.T + rig.T
            n = None if normals is None else normals @ rig.R.T
        z = p[:, 2]
        rng_ = np.linalg.norm(p, axis=1)
        front = z > 1e-3
        px = cam.project(p, allow_behind=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            if n is None:
                cos_t = np.ones(p.shape[0])
            else:
                cos_t = -(n * p).sum(axis=1) / (np.linalg.norm(n, axis=1) * rng_)
        facing = cos_t >= math.cos(math.radians(cfg.emission_half_angle_deg))
        zs = np.where(front, z, 1.0)
        sigma = np.sqrt(cfg.optics_sigma_px**2 + (cam.fx * cfg.led_radius_m / zs) ** 2)
        drawn = front & facing & ~hidden & _near_image(px, cam, 3.0 * sigma)
        flux = cfg.led_flux_1m * np.clip(cos_t, 0.0, 1.0) ** cfg.emission_exponent
        flux = flux / np.where(front, rng_, 1.0) ** 2
        return px, drawn, sigma, flux

    def render_points(
        self,
        leds_cam: ArrayLike,
        normals_cam: ArrayLike | None = None,
        occluded: ArrayLike | None = None,
    ) -> SpotProjection:
        """Where the LEDs [m, in ``cam``] image in each camera (ideal spot centres).

        ``visible_*``: drawn by :meth:`render` with its centre inside the image.
        """
        leds, normals, hidden = self._scene(leds_cam, normals_cam, occluded)
        pl, vl, sl, _ = self._camera_view("left", leds, normals, hidden[:, 0])
        pr, vr, sr, _ = self._camera_view("right", leds, normals, hidden[:, 1])
        vl &= self.rig.left.in_image(pl)
        vr &= self.rig.right.in_image(pr)
        pl = np.where(vl[:, None], pl, np.nan)
        pr = np.where(vr[:, None], pr, np.nan)
        return SpotProjection(pl, pr, vl, vr, sl, sr)

    def _scene(
        self, leds_cam: ArrayLike, normals_cam: ArrayLike | None, occluded: ArrayLike | None
    ) -> tuple[Array, Array | None, np.ndarray]:
        leds = _points(leds_cam, "leds_cam")
        n = leds.shape[0]
        normals = None
        if normals_cam is not None:
            normals = _points(normals_cam, "normals_cam")
            if normals.shape != leds.shape:
                raise ShapeError(
                    field="normals_cam",
                    value=f"shape {normals.shape}",
                    expected=f"one normal per LED, shape {leds.shape}",
                )
            if np.any(np.linalg.norm(normals, axis=1) < 1e-9):
                raise InputError(field="normals_cam", value="a zero vector", expected="non-zero")
        if occluded is None:
            hidden = np.zeros((n, 2), bool)
        else:
            occ = np.asarray(occluded)
            if occ.shape == (n,):
                hidden = np.repeat(occ.astype(bool)[:, None], 2, axis=1)
            elif occ.shape == (n, 2):
                hidden = occ.astype(bool)
            else:
                raise ShapeError(
                    field="occluded",
                    value=f"shape {occ.shape}",
                    expected=f"({n},) bools (both cameras) or ({n}, 2) (left, right)",
                )
        return leds, normals, hidden

    # --- rendering -----------------------------------------------------------------------

    def render(
        self,
        leds_cam: ArrayLike,
        normals_cam: ArrayLike | None = None,
        occluded: ArrayLike | None = None,
        stray: int = 0,
        timestamp: float = 0.0,
        *,
        stray_points_cam: ArrayLike | None = None,
        index: int | None = None,
    ) -> StereoFrame:
        """Render one stereo frame of LEDs at ``leds_cam`` (N, 3) [m] in ``cam``.

        Parameters
        ----------
        normals_cam: (N, 3) emission directions in ``cam`` (None = omnidirectional).
        occluded: (N,) hide the LED in both images, or (N, 2) per image (left, right).
        stray: number of random stray reflections added to *each* image.
        timestamp: the frame's time [s].
        stray_points_cam: (S, 3) reflective points [m] seen by both cameras (ghost 3D points).
        index: frame index (default: a running count).
        """
        if not (isinstance(stray, (int, np.integer)) and stray >= 0):
            raise InputError(field="stray", value=stray, expected="an integer ≥ 0")
        leds, normals, hidden = self._scene(leds_cam, normals_cam, occluded)
        extra = None if stray_points_cam is None else _points(stray_points_cam, "stray_points_cam")
        images = []
        for k, side in enumerate(("left", "right")):
            cam = self.rig.left if side == "left" else self.rig.right
            px, vis, sig, flux = self._camera_view(side, leds, normals, hidden[:, k])
            centers, sigmas, fluxes = [px[vis]], [sig[vis]], [flux[vis]]
            if extra is not None and extra.shape[0]:
                epx, evis, esig, eflux = self._camera_view(
                    side, extra, None, np.zeros(extra.shape[0], bool)
                )
                scale = self.config.stray_point_flux_1m / self.config.led_flux_1m
                centers.append(epx[evis])
                sigmas.append(esig[evis])
                fluxes.append(eflux[evis] * scale)
            signal = np.zeros(cam.height * cam.width)
            _add_round_spots(
                signal, cam, np.concatenate(centers), np.concatenate(sigmas), np.concatenate(fluxes)
            )
            if stray:
                self._add_strays(signal, cam, int(stray))
            images.append(self._sensor(signal.reshape(cam.height, cam.width)))
        i = self._frames if index is None else index
        self._frames += 1
        return StereoFrame(left=images[0], right=images[1], timestamp=timestamp, index=i)

    def _add_strays(self, signal: Array, cam: PinholeCamera, count: int) -> None:
        """Random reflections: anisotropic Gaussian spots anywhere in the image."""
        cfg = self.config
        rng = self.rng
        u = rng.uniform(4.0, cam.width - 5.0, count)
        v = rng.uniform(4.0, cam.height - 5.0, count)
        s_min = rng.uniform(*cfg.stray_sigma_px, count)
        s_maj = s_min * rng.uniform(*cfg.stray_elongation, count)
        ang = rng.uniform(0.0, math.pi, count)
        peak = rng.uniform(*cfg.stray_peak, count)
        h = int(min(math.ceil(3.5 * float(s_maj.max())), 15))
        k = np.arange(-h, h + 1, dtype=np.float64)
        x0 = np.round(u)
        y0 = np.round(v)
        X = x0[:, None, None] + k[None, None, :]
        Y = y0[:, None, None] + k[None, :, None]
        dx = X - u[:, None, None]
        dy = Y - v[:, None, None]
        c, s = np.cos(ang)[:, None, None], np.sin(ang)[:, None, None]
        a = (c * dx + s * dy) / s_maj[:, None, None]
        b = (-s * dx + c * dy) / s_min[:, None, None]
        val = peak[:, None, None] * np.exp(-0.5 * (a * a + b * b))
        _accumulate(signal, cam, np.broadcast_to(X, val.shape), np.broadcast_to(Y, val.shape), val)

    def _sensor(self, signal: Array) -> np.ndarray:
        """Background, noise, quantisation and saturation."""
        cfg = self.config
        img = signal
        if cfg.shot_noise:
            pos = signal > 0
            img = signal.copy()
            img[pos] += np.sqrt(signal[pos] / cfg.electrons_per_level) * self.rng.standard_normal(
                int(pos.sum())
            )
        img = img + cfg.background
        if cfg.read_noise > 0:
            img += cfg.read_noise * self.rng.standard_normal(signal.shape, dtype=np.float32)
        return np.clip(np.rint(img), 0.0, min(cfg.saturation, 255.0)).astype(np.uint8)

    # --- chessboard ------------------------------------------------------------------------

    def render_chessboard(
        self,
        T_cam_board: ArrayLike,
        cols: int,
        rows: int,
        square: float,
        *,
        white: float = 210.0,
        black: float = 25.0,
        surround: float = 70.0,
        blur_sigma_px: float = 0.7,
        timestamp: float = 0.0,
    ) -> StereoFrame:
        """Render a chessboard of ``cols × rows`` inner corners with ``square`` [m] squares.

        The board frame has its origin at the first inner corner, x along the ``cols``
        corners, y along the ``rows`` corners, z out of the back of the board; inner
        corner ``(i, j)`` is at ``(i·square, j·square, 0)``.  The squares next to corner 0
        on the outside, ``(−1, −1)``, is black; one square of white margin surrounds the
        pattern.  Every pixel's (distorted) ray is intersected with the board plane and
        the pattern is box-filtered over the pixel's footprint, then blurred
        (``blur_sigma_px``) and noised with the sensor model (read and shot noise).
        """
        T = validate_transform(T_cam_board, "T_cam_board")
        for name, val in (("cols", cols), ("rows", rows)):
            if not (isinstance(val, (int, np.integer)) and val >= 2):
                raise InputError(field=name, value=val, expected="an integer ≥ 2 (inner corners)")
        if not (math.isfinite(square) and 0 < square < 1.0):
            raise InputError(field="square", value=square, expected="a square side in (0, 1) [m]")
        images = []
        for side in ("left", "right"):
            cam = self.rig.left if side == "left" else self.rig.right
            T_x_board = T if side == "left" else self.rig.T_right_cam @ T
            img = board_image(
                cam,
                pixel_rays(self._rays, side, cam),
                T_x_board,
                cols,
                rows,
                square,
                white,
                black,
                surround,
            )
            if blur_sigma_px > 0:
                img = cv2.GaussianBlur(img, (0, 0), blur_sigma_px)
            sig = img - self.config.background
            images.append(self._sensor(np.maximum(sig, 0.0)))
        i = self._frames
        self._frames += 1
        return StereoFrame(left=images[0], right=images[1], timestamp=timestamp, index=i)


def _near_image(px: Array, cam: PinholeCamera, margin: Array) -> np.ndarray:
    """Spots whose centre is outside the image but within ``margin`` [px] of it."""
    with np.errstate(invalid="ignore"):
        return (
            (px[:, 0] >= -0.5 - margin)
            & (px[:, 0] <= cam.width - 0.5 + margin)
            & (px[:, 1] >= -0.5 - margin)
            & (px[:, 1] <= cam.height - 0.5 + margin)
        )


def _add_round_spots(
    signal: Array, cam: PinholeCamera, centers: Array, sigmas: Array, fluxes: Array
) -> None:
    """Pixel-integrated isotropic Gaussians (separable erf), each in a small window."""
    if centers.shape[0] == 0:
        return
    h = int(min(math.ceil(4.0 * float(sigmas.max())), 20))
    k = np.arange(-h, h + 1, dtype=np.float64)
    u, v = centers[:, 0], centers[:, 1]
    xs = np.round(u)[:, None] + k[None, :]
    ys = np.round(v)[:, None] + k[None, :]
    sg = sigmas[:, None]
    gx = ndtr((xs + 0.5 - u[:, None]) / sg) - ndtr((xs - 0.5 - u[:, None]) / sg)
    gy = ndtr((ys + 0.5 - v[:, None]) / sg) - ndtr((ys - 0.5 - v[:, None]) / sg)
    val = fluxes[:, None, None] * gy[:, :, None] * gx[:, None, :]
    X = np.broadcast_to(xs[:, None, :], val.shape)
    Y = np.broadcast_to(ys[:, :, None], val.shape)
    _accumulate(signal, cam, X, Y, val)


def _accumulate(signal: Array, cam: PinholeCamera, X: Array, Y: Array, val: Array) -> None:
    inside = (X >= 0) & (X < cam.width) & (Y >= 0) & (Y < cam.height)
    flat = (Y[inside] * cam.width + X[inside]).astype(np.intp)
    signal += np.bincount(flat, weights=val[inside], minlength=signal.size)


class SimulatedSource(FrameSource):
    """A :class:`FrameSource` rendering a scene over time with a simulated camera.

    ``scene(t)`` returns ``(leds_cam (N, 3), normals_cam (N, 3) | None, occluded | None)``
    for time ``t`` [s]; frames are taken at ``fps`` [Hz] for ``n_frames`` frames.
    """

    def __init__(
        self,
        camera: SimulatedStereoCamera,
        scene: Callable[[float], tuple[ArrayLike, ArrayLike | None, ArrayLike | None]],
        n_frames: int,
        fps: float = 48.0,
        stray: int = 0,
    ) -> None:
        if not (isinstance(n_frames, (int, np.integer)) and n_frames >= 0):
            raise InputError(field="n_frames", value=n_frames, expected="an integer ≥ 0")
        if not (math.isfinite(fps) and fps > 0):
            raise InputError(field="fps", value=fps, expected="a positive frame rate [Hz]")
        self.camera = camera
        self.scene = scene
        self.n_frames = int(n_frames)
        self.fps = float(fps)
        self.stray = stray
        self._next = 0

    def read(self) -> StereoFrame | None:
        if self._next >= self.n_frames:
            return None
        i = self._next
        self._next += 1
        t = i / self.fps
        leds, normals, occluded = self.scene(t)
        return self.camera.render(leds, normals, occluded, self.stray, t, index=i)


__all__ = [
    "SimCameraConfig",
    "SimulatedSource",
    "SimulatedStereoCamera",
    "SpotProjection",
    "chessboard_poses",
]
