"""Simulated IR stereo camera: the embedded default input of the tracker.

Renders the left/right 8-bit images a stereo IR camera (the Bumblebee2 of paper III.B)
would take of active LED markers, for the tracker's tests, the freehand world
(:mod:`navigation.sim.world`) and the robot scene (:mod:`robot.sim.camera`) alike:

* each LED is a blurred spot, a Gaussian of ``σ² = σ_optics² + (f r_led / Z)²`` [px]
  (the LED's apparent size shrinks with distance; ≈ 1–3 px over 0.25–1 m), integrated
  over each pixel's area, with a flux ``∝ cos(θ)^p / range²`` (``θ`` = angle between the
  LED's normal and the direction to the camera) — :mod:`navigation.sim.spots`;
* LEDs emit in a cone (half-angle ``emission_half_angle_deg``): an LED facing away from a
  camera is not drawn in that camera's image;
* optional centroid noise: each LED's spot centre displaced by ``centroid_noise_px`` per
  axis, independently in each image (LED shape, pixel response, lens imperfections; the
  pixel noise alone scatters a bright spot's centroid by only ≈ 0.01 px);
* a background level, Gaussian read noise and optional shot noise, 8-bit quantisation
  and saturation at 255 — :mod:`navigation.sim.sensor`;
* optional stray reflections (random, possibly elongated spots independently per image,
  or reflective 3D points seen by both cameras) and occlusion of chosen LEDs.

Spots are computed only in small windows around their centres, as sparse pixel lists.  The
read noise is either drawn fresh for the whole frame (``noise_pool = 0``, the default and the
exact model, ≈ 10 ms a stereo frame) or taken from a pool of pre-drawn fields
(``noise_pool ≥ 1``, :meth:`SimCameraConfig.realtime`, ≈ 1 ms): only the lit pixels are
then computed.  The two paths draw the spots identically — with the read noise off they give
bit-identical images — and the pooled path's pixel noise has the fresh path's per-frame
statistics (:mod:`navigation.sim.sensor`), so detected spot centroids differ between them
only by the per-frame pixel noise (≈ 0.01 px; ``tests/navigation/test_sim_render.py``).
Everything is seeded (:class:`numpy.random.Generator`), hence deterministic.

Also renders chessboard pairs for the stereo calibration (:meth:`render_chessboard`,
drawn by :mod:`navigation.sim.board`, always with fresh noise).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import ArrayLike

from navigation.sim.board import board_image, chessboard_poses, pixel_rays
from navigation.sim.camera_config import REALTIME_NOISE_POOL, SimCameraConfig
from navigation.sim.sensor import SimSensor
from navigation.sim.spots import led_spots, merge, round_spots, stray_spots
from navigation.vision.camera import StereoRig
from navigation.vision.frames import FrameSource, StereoFrame
from planning.errors import InputError, ShapeError
from planning.se3 import Array, as_array, validate_transform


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
    """A seeded simulated stereo IR camera for a :class:`~navigation.vision.camera.StereoRig`."""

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
        self._sensors = tuple(
            SimSensor(self.config, cam.width, cam.height, self.rng) for cam in (rig.left, rig.right)
        )

    # --- LED geometry --------------------------------------------------------------------

    def _camera_view(
        self, side: str, leds: Array, normals: Array | None, hidden: np.ndarray
    ) -> tuple[Array, np.ndarray, Array, Array]:
        """(px, drawn, sigma, flux) of the LEDs in camera ``side``.

        ``drawn``: in front, facing the camera, not hidden, and the spot (±3σ) overlaps
        the image.
        """
        rig = self.rig
        if side == "left":
            return led_spots(rig.left, self.config, leds, normals, hidden)
        p = leds @ rig.R.T + rig.T
        n = None if normals is None else normals @ rig.R.T
        return led_spots(rig.right, self.config, p, n, hidden)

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
        cfg, rng = self.config, self.rng
        images = []
        for k, side in enumerate(("left", "right")):
            cam = self.rig.left if side == "left" else self.rig.right
            px, vis, sig, flux = self._camera_view(side, leds, normals, hidden[:, k])
            centers, sigmas, fluxes = [px[vis]], [sig[vis]], [flux[vis]]
            if cfg.centroid_noise_px > 0 and len(centers[0]):
                centers[0] = centers[0] + rng.normal(0.0, cfg.centroid_noise_px, centers[0].shape)
            if extra is not None and extra.shape[0]:
                epx, evis, esig, eflux = self._camera_view(
                    side, extra, None, np.zeros(extra.shape[0], bool)
                )
                centers.append(epx[evis])
                sigmas.append(esig[evis])
                fluxes.append(eflux[evis] * (cfg.stray_point_flux_1m / cfg.led_flux_1m))
            spots = round_spots(
                cam.width, cam.height,
                np.concatenate(centers), np.concatenate(sigmas), np.concatenate(fluxes),
            )  # fmt: skip
            if stray:
                spots = merge(spots, stray_spots(rng, cam.width, cam.height, int(stray), cfg))
            images.append(self._sensors[k].expose(*spots, rng))
        i = self._frames if index is None else index
        self._frames += 1
        return StereoFrame(left=images[0], right=images[1], timestamp=timestamp, index=i)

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
            images.append(self._sensors[len(images)].expose_dense(np.maximum(sig, 0.0), self.rng))
        i = self._frames
        self._frames += 1
        return StereoFrame(left=images[0], right=images[1], timestamp=timestamp, index=i)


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
    "REALTIME_NOISE_POOL",
    "SimCameraConfig",
    "SimulatedSource",
    "SimulatedStereoCamera",
    "SpotProjection",
    "chessboard_poses",
]
