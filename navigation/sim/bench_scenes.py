"""The tracking benchmark's seeded scenes (:mod:`navigation.sim.bench_tracking`): markers
at random poses facing the simulated Bumblebee2 (:func:`make_scenes`), the same in motion
as a live camera streams them (:func:`make_sequences`), generated 4-LED designs for the
scaling rows (:func:`benchmark_designs`) and their rendering (:func:`render`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from navigation.markers.geometry import MarkerGeometry
from navigation.sim.camera import SimulatedStereoCamera
from navigation.sim.marker_leds import posed_leds
from navigation.vision.camera import StereoRig
from navigation.vision.frames import StereoFrame

#: Frames per sequence of :func:`make_sequences` (1 s at 48 Hz) and its hand motion.
SEQUENCE_FRAMES = 48
MOTION_AMPLITUDE_M = 0.005
MOTION_ROTATION_DEG = 5.0


def benchmark_designs(n: int, seed: int = 7) -> list[MarkerGeometry]:
    """``n`` extra planar 4-LED designs (seeded), in the spirit of commercial markers:
    LEDs ≥ 15 mm apart within a 70 × 50 mm plate, every segment length unique (≥ 4 mm
    apart) within a design."""
    rng = np.random.default_rng(seed)
    out: list[MarkerGeometry] = []
    while len(out) < n:
        pts = np.c_[rng.uniform(0, 0.07, 4), rng.uniform(0, 0.05, 4), np.zeros(4)]
        d = np.linalg.norm(pts[:, None] - pts[None], axis=2)[np.triu_indices(4, 1)]
        if d.min() < 0.015 or np.diff(np.sort(d)).min() < 0.004:
            continue
        q = pts - pts.mean(axis=0)
        if np.linalg.svd(q, compute_uv=False)[1] < 0.01:
            continue
        out.append(MarkerGeometry(f"B{len(out) + 1}", q, np.array([0.0, 0.0, 1.0])))
    return out


def _facing_pose(rng: np.random.Generator, position: np.ndarray, max_tilt_deg: float) -> Any:
    """A pose at ``position`` whose +z (the LED normal) points toward the camera,
    tilted by up to ``max_tilt_deg``, with a random roll."""
    to_cam = -position / np.linalg.norm(position)
    axis = np.cross(to_cam, rng.normal(size=3))
    axis /= np.linalg.norm(axis)
    n = Rotation.from_rotvec(axis * np.radians(max_tilt_deg) * np.sqrt(rng.uniform())).apply(to_cam)
    z = np.array([0.0, 0.0, 1.0])
    c = np.cross(z, n)
    s = np.linalg.norm(c)
    align = Rotation.from_rotvec(c / s * np.arctan2(s, z @ n)) if s > 1e-9 else Rotation.identity()
    R = (align * Rotation.from_rotvec([0.0, 0.0, rng.uniform(0, 2 * np.pi)])).as_matrix()
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = position
    return T


def make_scenes(
    rig: StereoRig,
    markers: Sequence[MarkerGeometry],
    n: int,
    seed: int,
    depth: tuple[float, float] = (0.35, 0.75),
    max_tilt_deg: float = 55.0,
    min_separation_px: float = 110.0,
) -> list[list[np.ndarray]]:
    """``n`` scenes: one ``T_cam_marker`` per marker, all LEDs inside both images with a
    20 px margin and the markers' image centres ``min_separation_px`` apart (placed on a
    jittered grid of cells over the part of the left image the right camera also sees
    at the nearest depth)."""
    rng = np.random.default_rng(seed)
    w, h = rig.left.image_size
    k = len(markers)
    fb = rig.left.K[0, 0] * rig.baseline
    u0 = min(20.0 + fb / depth[0], 0.6 * w)
    cols = int(np.ceil(np.sqrt(k * (w - u0) / h)))
    rows = int(np.ceil(k / cols))
    K_inv = np.linalg.inv(rig.left.K)
    scenes: list[list[np.ndarray]] = []
    while len(scenes) < n:
        cells = rng.permutation(rows * cols)[:k]
        poses: list[np.ndarray] = []
        centres = []
        for m, cell in zip(markers, cells):
            r, c = divmod(int(cell), cols)
            for _ in range(200):
                u = u0 + (c + rng.uniform(0.2, 0.8)) * (w - u0) / cols
                v = (r + rng.uniform(0.2, 0.8)) * h / rows
                p = rng.uniform(*depth) * (K_inv @ [u, v, 1.0])
                T = _facing_pose(rng, p, max_tilt_deg)
                pl, pr = rig.project(m.leds @ T[:3, :3].T + T[:3, 3])
                lo, hi = np.array([20.0, 20.0]), np.array([w - 20.0, h - 20.0])
                if np.all((pl > lo) & (pl < hi)) and np.all((pr > lo) & (pr < hi)):
                    poses.append(T)
                    centres.append(pl.mean(axis=0))
                    break
            else:
                break
        if len(poses) < k:
            continue
        cc = np.array(centres)
        sep = np.linalg.norm(cc[:, None] - cc[None], axis=2) + np.eye(k) * 1e9
        if sep.min() >= min_separation_px:
            scenes.append(poses)
    return scenes


def make_sequences(
    rig: StereoRig,
    markers: Sequence[MarkerGeometry],
    n: int,
    seed: int,
    seq_len: int = SEQUENCE_FRAMES,
    **scene_args: Any,
) -> list[list[np.ndarray]]:
    """``n`` frames of markers in motion, as a live camera sees them: sequences of
    ``seq_len`` frames at 48 Hz, each starting from a scene of :func:`make_scenes` (the
    markers jump between sequences: a loss and a re-acquisition), every marker moving by
    a seeded smooth hand motion about its start pose — per axis a sinusoid of
    ``MOTION_AMPLITUDE_M`` (5 mm) and a rotation of ``MOTION_ROTATION_DEG`` (5°), both at
    0.5–2 Hz: up to ≈ 60 mm/s and 60°/s, the speeds of a hand holding a handpiece."""
    rng = np.random.default_rng(seed + 1000)
    starts = make_scenes(rig, markers, -(-n // seq_len), seed, **scene_args)
    out: list[list[np.ndarray]] = []
    for start in starts:
        k = len(start)
        amp = rng.uniform(-1.0, 1.0, (k, 3)) * MOTION_AMPLITUDE_M
        rot = rng.uniform(-1.0, 1.0, (k, 3)) * np.radians(MOTION_ROTATION_DEG)
        freq = rng.uniform(0.5, 2.0, (k, 1)) * 2.0 * np.pi
        phase = rng.uniform(0.0, 2.0 * np.pi, (k, 1))
        for i in range(seq_len):
            if len(out) == n:
                break
            s = np.sin(freq * (i / 48.0) + phase) - np.sin(phase)  # 0 at the start
            poses = []
            for T0, a, r, si in zip(start, amp, rot, s):
                T = T0.copy()
                T[:3, :3] = Rotation.from_rotvec(r * si[0]).as_matrix() @ T0[:3, :3]
                T[:3, 3] = T0[:3, 3] + a * si[0]
                poses.append(T)
            out.append(poses)
    return out


def render(
    cam: SimulatedStereoCamera,
    markers: Sequence[MarkerGeometry],
    scenes: list[list[np.ndarray]],
    stray: int,
) -> list[StereoFrame]:
    frames = []
    for i, poses in enumerate(scenes):
        placed = [posed_leds(m, T) for m, T in zip(markers, poses)]
        leds = np.vstack([p for p, _ in placed])
        normals = np.vstack([n for _, n in placed])
        frames.append(cam.render(leds, normals, stray=stray, timestamp=i / 48.0))
    return frames


__all__ = [
    "MOTION_AMPLITUDE_M",
    "MOTION_ROTATION_DEG",
    "SEQUENCE_FRAMES",
    "benchmark_designs",
    "make_scenes",
    "make_sequences",
    "render",
]
