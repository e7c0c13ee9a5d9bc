"""Tracking benchmark: throughput and accuracy of the image-level tracker.

Scenes (seeded): the default T, L and Seven markers at random poses 0.35–0.75 m from the
simulated Bumblebee2, facing the camera within 55°, apart in the images, plus 3 stray
reflection spots per image.  The live figures run on *sequences*
(:func:`make_sequences`): 48 frames (1 s at 48 Hz) of a hand's motion about each start
pose, then a jump to the next scene (a loss and a re-acquisition), as a camera streams
them to the tracker, which tracks the markers in windows
(:mod:`navigation.tracking.windowed`) and searches the full frame on a loss and every
``full_every`` frames.  ``n_frames`` stereo pairs are rendered first (rendering is not
timed), then :meth:`Tracker.process` runs over all of them on one core.

Figures:

* ``pairs_per_s`` / ``ms_per_pair``: tracker throughput on the live sequences (best of
  ``repeats`` passes); ``windowed_fraction``: the frames tracked in windows.
* ``acquisition``: the same figures and accuracy on independent scenes (every frame a
  new scene) searched in full with the windows off — the cost of finding markers from
  nothing, which the live figures pay on a loss and on the periodic search.
* ``floor_ratio``: time per pair ÷ time of a bare ``cv2.threshold`` over both images,
  measured on the same frames in the same run — the cost of the pipeline in units of
  the cheapest possible image pass, comparable across machines.
* ``stages_ms``: the acquisition pass split into blobs, stereo matching and
  identification.
* ``identified_fraction``: markers reported with a pose that puts every LED within 10 mm
  of the truth, over all markers in the scenes; ``wrong_poses``: poses farther off (a
  wrong identification, or a pose ruined by a corrupted LED point; should be 0).
* ``position_error_mm_rms`` / ``rotation_error_deg_rms``: over the identified markers, at
  ``centroid_noise_px`` (0.1 px, the noise both simulated worlds use; 0 makes a bench
  camera that flatters the tracker 10×); ``tip_error_mm_rms``: the error of a point
  ``lever_arm_mm`` (100 mm) from each marker's LED centroid in its plane — what a tool tip
  or a drill site that far from the marker sees.
* ``scaling``: the time ratio against the base scene for 12 markers (the 3 defaults and
  9 generated 4-LED designs) and for 50 stray spots per image, and the rows of
  ``scaling_ratio``: 12 markers with 50 strays per image against 3 markers with none
  (live sequences, each row with its identified and windowed fractions).
* ``kernels``: ``"numba"`` when the compiled kernels ran (:mod:`navigation.vision.kernels`,
  the ``speed`` extra; ``DENTNAV_KERNELS=numpy`` forces the numpy path), else ``"numpy"``;
  they are compiled (or loaded from their cache) before any timing.
* ``numpy_call_us``: cost of one small numpy call in this run — the tracker is a few
  hundred such calls per pair, so this says how loaded the machine was.
* ``cpu``: the same throughput, floor ratio, scaling figures and ``scaling_ratio`` from
  the thread's CPU time, and ``live_stages_ms``: the live pass's CPU time per frame
  tracked in windows (``windowed_frame``, of which ``windows_blobs`` the detection in its
  windows) and per frame searched in full (``full_frame``) — where a pair's time goes
  (``time.thread_time``) instead of the wall clock: on a shared machine the wall clock also
  counts the time other processes held the core, the CPU time does not.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import cv2
import numpy as np

from navigation.markers.geometry import default_markers
from navigation.sim.bench_scenes import (
    SEQUENCE_FRAMES,
    benchmark_designs,
    make_scenes,
    make_sequences,
    render,
)
from navigation.sim.camera import SimCameraConfig, SimulatedStereoCamera
from navigation.tracking.tracker import Tracker, TrackerConfig
from navigation.tracking.windowed import WindowConfig
from navigation.vision import kernels
from navigation.vision.blobs import detect_blobs_pair
from navigation.vision.camera import bumblebee2
from navigation.vision.frames import StereoFrame
from navigation.vision.stereo import match_and_triangulate
from navigation.vision.windows import detect_in_windows
from planning.errors import InputError
from planning.se3 import rotation_distance

#: Distance [m] of the reported tip error's point from each marker's LED centroid.
LEVER_ARM_M = 0.100

#: Targets of the issue (reported next to the figures, never used to tune them).
TARGETS = {"pairs_per_s": 2000.0, "floor_ratio": 15.0, "scaling_time_ratio": 2.5}


def _time_pass(fn: Any, frames: list[StereoFrame], repeats: int) -> float:
    return _time_passes(fn, frames, repeats)[0]


def _time_passes(fn: Any, frames: list[StereoFrame], repeats: int) -> tuple[float, float]:
    """Best (wall, CPU) time per frame [s] of ``repeats`` passes over ``frames``."""
    best_wall = best_cpu = np.inf
    for _ in range(repeats):
        c0 = time.thread_time()
        t0 = time.perf_counter()
        for f in frames:
            fn(f)
        best_wall = min(best_wall, (time.perf_counter() - t0) / len(frames))
        best_cpu = min(best_cpu, (time.thread_time() - c0) / len(frames))
    return float(best_wall), float(best_cpu)


def _numpy_call_us() -> float:
    """Cost of one small numpy call [µs] in this run: how loaded the machine was."""
    a = np.ones(16)
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(2000):
            np.add(a, a)
        best = min(best, (time.perf_counter() - t0) / 2000)
    return float(best * 1e6)


def _accuracy(
    tracker: Tracker,
    frames: list[StereoFrame],
    scenes: list[list[np.ndarray]],
    lever_arm: float = LEVER_ARM_M,
) -> dict[str, Any]:
    pos, rot, tip = [], [], []
    n_total = n_ok = n_wrong = 0
    status: dict[str, int] = {}
    for f, poses in zip(frames, scenes):
        res = tracker.process(f)
        for m, T in zip(tracker.markers, poses):
            n_total += 1
            mp = res.markers[m.name]
            status[mp.status.value] = status.get(mp.status.value, 0) + 1
            if not mp.has_pose:
                continue
            e_p = float(np.linalg.norm(mp.T_cam_marker[:3, 3] - T[:3, 3]))
            e_r = float(np.degrees(rotation_distance(mp.T_cam_marker, T)))
            led_err = np.linalg.norm(
                (mp.T_cam_marker[:3, :3] - T[:3, :3]) @ m.leds.T
                + (mp.T_cam_marker[:3, 3] - T[:3, 3])[:, None],
                axis=0,
            )
            if led_err.max() > 10e-3:
                n_wrong += 1
                continue
            n_ok += 1
            pos.append(e_p)
            rot.append(e_r)
            p_tip = m.leds.mean(axis=0) + np.array([0.0, -lever_arm, 0.0])
            tip.append(float(np.linalg.norm(
                (mp.T_cam_marker[:3, :3] - T[:3, :3]) @ p_tip + mp.T_cam_marker[:3, 3] - T[:3, 3]
            )))  # fmt: skip
    return {
        "identified_fraction": n_ok / max(n_total, 1),
        "wrong_poses": n_wrong,
        "status_counts": status,
        "position_error_mm_rms": float(np.sqrt(np.mean(np.square(pos))) * 1e3) if pos else None,
        "rotation_error_deg_rms": float(np.sqrt(np.mean(np.square(rot)))) if rot else None,
        "tip_error_mm_rms": float(np.sqrt(np.mean(np.square(tip))) * 1e3) if tip else None,
        "markers_total": n_total,
    }


def _live_split(tracker: Tracker, frames: list[StereoFrame], repeats: int) -> dict[str, Any]:
    """CPU time [ms] per frame of the live pass split by kind — tracked in windows or
    searched in full — and, of the windowed frames, the detection in their windows alone
    (best of ``repeats`` passes, each from a fresh state)."""
    best: dict[str, float] = {}
    for _ in range(repeats):
        tracker.reset()
        cpu = {"windowed": 0.0, "full": 0.0, "windows_blobs": 0.0}
        n = {"windowed": 0, "full": 0}
        wins = []
        for f in frames:
            c0 = time.thread_time()
            res = tracker.process(f)
            dt = time.thread_time() - c0
            kind = "full" if res.windows is None else "windowed"
            cpu[kind] += dt
            n[kind] += 1
            if res.windows is not None:
                wins.append((f, res.windows))
        c0 = time.thread_time()
        for f, (wl, wr) in wins:
            detect_in_windows(f.left, f.right, list(wl), list(wr), tracker.config.blob)
        cpu["windows_blobs"] = time.thread_time() - c0
        per = {
            "windowed_frame": cpu["windowed"] / max(n["windowed"], 1),
            "full_frame": cpu["full"] / max(n["full"], 1),
            "windows_blobs": cpu["windows_blobs"] / max(n["windowed"], 1),
        }
        for k, v in per.items():
            best[k] = min(best.get(k, np.inf), v * 1e3)
    return best


def _tracked_fraction(tracker: Tracker, frames: list[StereoFrame]) -> float:
    """Fraction of ``frames`` tracked in windows (one pass from a fresh state)."""
    tracker.reset()
    n = sum(tracker.process(f).windows is not None for f in frames)
    return n / max(len(frames), 1)


def run_benchmark(
    n_frames: int = 200, seed: int = 0, repeats: int = 3, centroid_noise_px: float = 0.1
) -> dict[str, Any]:
    """Run the benchmark and return the figures as a JSON-ready dict (``centroid_noise_px``
    [px] per image, as the simulated worlds render it; the tracker is told the same)."""
    if n_frames < 1 or repeats < 1:
        raise InputError(field="n_frames", value=n_frames, expected="≥ 1 frames and ≥ 1 repeats")
    backend = kernels.warm_up()  # the JIT (or its cache) before any timing
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        rig = bumblebee2()
        cam = SimulatedStereoCamera(
            rig, SimCameraConfig(centroid_noise_px=centroid_noise_px), seed=seed
        )
        tcfg = TrackerConfig(centroid_noise_px=max(centroid_noise_px, 0.05))
        full_cfg = dataclasses.replace(tcfg, windows=WindowConfig(enabled=False))
        base_markers = default_markers()
        # live: markers in motion, tracked in windows
        seqs = make_sequences(rig, base_markers, n_frames, seed)
        frames = render(cam, base_markers, seqs, stray=3)
        tracker = Tracker(rig, base_markers, tcfg)
        tracker.process(frames[0])  # warm-up
        t_pair, c_pair = _time_passes(tracker.process, frames, repeats)

        def floor(f: StereoFrame) -> None:
            cv2.threshold(f.left, 60, 255, cv2.THRESH_BINARY)
            cv2.threshold(f.right, 60, 255, cv2.THRESH_BINARY)

        t_floor, c_floor = _time_passes(floor, frames, repeats)
        acc = _accuracy(tracker, frames, seqs)
        windowed = _tracked_fraction(tracker, frames)
        live = _live_split(tracker, frames, repeats)
        # acquisition: every frame a new scene, searched in full (windows off)
        scenes = make_scenes(rig, base_markers, n_frames, seed)
        frames_acq = render(cam, base_markers, scenes, stray=3)
        acquirer = Tracker(rig, base_markers, full_cfg)
        acquirer.process(frames_acq[0])
        t_acq, c_acq = _time_passes(acquirer.process, frames_acq, repeats)
        acc_acq = _accuracy(acquirer, frames_acq, scenes)
        blobs = [detect_blobs_pair(f.left, f.right, tracker.config.blob) for f in frames_acq]
        t_blobs = _time_pass(
            lambda f: detect_blobs_pair(f.left, f.right, tracker.config.blob), frames_acq, repeats
        )
        pts = [match_and_triangulate(rig, bl, br) for bl, br in blobs]
        t0 = time.perf_counter()
        for bl, br in blobs:
            match_and_triangulate(rig, bl, br)
        t_stereo = (time.perf_counter() - t0) / len(blobs)
        t0 = time.perf_counter()
        for p in pts:
            acquirer.identifier.run(p.points)
        t_ident = (time.perf_counter() - t0) / len(pts)
        # scaling rows (live sequences)
        n_small = max(1, min(n_frames, 60))
        extra = benchmark_designs(9)
        m12 = base_markers + extra
        seqs12 = make_sequences(
            rig, m12, n_small, seed + 1, depth=(0.5, 0.75), min_separation_px=70.0
        )
        rows: dict[str, dict[str, Any]] = {}
        for key, markers, sq, stray in (
            ("markers_12", m12, seqs12, 3),
            ("stray_50", base_markers, seqs[:n_small], 50),
            ("markers_12_stray_50", m12, seqs12, 50),
            ("markers_3_stray_0", base_markers, seqs[:n_small], 0),
        ):
            fr = render(cam, markers, sq, stray=stray)
            trk = Tracker(rig, markers, tcfg)
            trk.process(fr[0])
            t_k, c_k = _time_passes(trk.process, fr, repeats)
            a_k = _accuracy(trk, fr, sq)
            rows[key] = {
                "time_ratio": t_k / t_pair,
                "ms_per_pair": t_k * 1e3,
                "cpu_ms_per_pair": c_k * 1e3,
                "identified_fraction": a_k["identified_fraction"],
                "wrong_poses": a_k["wrong_poses"],
                "windowed_fraction": _tracked_fraction(trk, fr),
            }
    finally:
        cv2.setNumThreads(threads)
    r12, r50 = rows["markers_12"], rows["stray_50"]
    big, small = rows["markers_12_stray_50"], rows["markers_3_stray_0"]
    result = {
        "pairs_per_s": 1.0 / t_pair,
        "ms_per_pair": t_pair * 1e3,
        "floor_ms": t_floor * 1e3,
        "floor_ratio": t_pair / t_floor,
        "windowed_fraction": windowed,
        "stages_ms": {
            "blobs": t_blobs * 1e3,
            "stereo": t_stereo * 1e3,
            "identify": t_ident * 1e3,
        },
        **acc,
        "acquisition": {
            "pairs_per_s": 1.0 / t_acq,
            "ms_per_pair": t_acq * 1e3,
            "floor_ratio": t_acq / t_floor,
            "cpu_ms_per_pair": c_acq * 1e3,
            "identified_fraction": acc_acq["identified_fraction"],
            "wrong_poses": acc_acq["wrong_poses"],
            "position_error_mm_rms": acc_acq["position_error_mm_rms"],
            "rotation_error_deg_rms": acc_acq["rotation_error_deg_rms"],
        },
        "scaling": {
            "markers_12": {k: r12[k] for k in _ROW_KEYS},
            "stray_50": {k: r50[k] for k in _ROW_KEYS},
            "markers_12_stray_50": big,
            "markers_3_stray_0": small,
        },
        "scaling_ratio": big["ms_per_pair"] / small["ms_per_pair"],
        "numpy_call_us": _numpy_call_us(),
        "kernels": backend,
        "cpu": {
            "pairs_per_s": 1.0 / c_pair,
            "ms_per_pair": c_pair * 1e3,
            "floor_ms": c_floor * 1e3,
            "floor_ratio": c_pair / c_floor,
            "scaling_time_ratio": {
                "markers_12": r12["cpu_ms_per_pair"] / (c_pair * 1e3),
                "stray_50": r50["cpu_ms_per_pair"] / (c_pair * 1e3),
            },
            "scaling_ratio": big["cpu_ms_per_pair"] / small["cpu_ms_per_pair"],
            "acquisition_ms_per_pair": c_acq * 1e3,
            "live_stages_ms": live,
        },
        "frames": n_frames,
        "seed": seed,
        "sequence_frames": SEQUENCE_FRAMES,
        "centroid_noise_px": centroid_noise_px,
        "lever_arm_mm": LEVER_ARM_M * 1e3,
        "image_size": list(rig.left.image_size),
        "targets": TARGETS,
    }
    result["meets_targets"] = {
        "pairs_per_s": result["pairs_per_s"] >= TARGETS["pairs_per_s"],
        "floor_ratio": result["floor_ratio"] <= TARGETS["floor_ratio"],
        "scaling": max(r12["time_ratio"], r50["time_ratio"]) <= TARGETS["scaling_time_ratio"],
        "scaling_ratio": result["scaling_ratio"] <= TARGETS["scaling_time_ratio"],
    }
    return result


#: The keys of the ``markers_12`` / ``stray_50`` rows (as before the live bench).
_ROW_KEYS = ("time_ratio", "ms_per_pair", "identified_fraction", "wrong_poses")


__all__ = [
    "TARGETS",
    "benchmark_designs",
    "make_scenes",
    "make_sequences",
    "render",
    "run_benchmark",
]
