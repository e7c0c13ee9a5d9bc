"""Benchmark: neural vs geometric marker recognition on the same held-out frames (JSON).

Each frame: one marker (T, L or Seven, uniformly) at 0.3–0.8 m in front of the default rig,
its normal tilted up to ``max_tilt`` from the line of sight with a random roll, in half the
frames one LED occluded in both images, ``stray`` random reflections per image — rendered by
:class:`navigation.sim.camera.SimulatedStereoCamera`, blobs found by
:func:`navigation.vision.blobs.detect_blobs`, Gaussian centroid noise of ``centroid_noise_px`` added
(the simulator's spots are cleaner than a real sensor's; 0.1 px is the tracker's design
figure), matched and triangulated by :func:`navigation.vision.stereo.match_and_triangulate`.  Seeds differ from training, so the poses are
held out.  Then on the same blobs/points:

- ``geometric``: :func:`navigation.markers.identify.identifier.identify_markers` (3-D distances + SVD);
- ``neural``: :func:`navigation.neural.identify.identify_neural` (network on 2-D blobs → LED
  labels → SVD on the triangulated points); ``raw_*``: the network's own rotation;
- ``monocular``: the left camera alone — network + PnP (:mod:`navigation.neural.monocular`).

``class_accuracy``: the true marker gets a pose and no other marker does, over the frames whose
visible LEDs are not congruent to a view of another marker nor collinear (``congruent_views``
counts the others: no method can identify or pose those; ``wrong`` = a pose under the wrong
name).  Rotation errors
[deg] are the angle of ``R_trueᵀ R_est`` and, per axis, the components of its rotation vector
(about the marker's X, Y, Z: the paper's Rx, Ry, Rz).  ``us_per_marker``: identification time
(rendering, blob detection and triangulation excluded) per frame of one marker [µs], median.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from itertools import pairwise
from typing import Any

import numpy as np

from navigation.neural.dataset import R_VIEW_FACING, marker_table, random_rotations
from navigation.neural.features import view_frames
from navigation.neural.monocular import monocular_poses
from navigation.neural.pnp import rotation_error_axes
from planning.se3 import Array


def _stats(values: list[float]) -> dict[str, float]:
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return {"median": float("nan"), "p95": float("nan")}
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95))}


def _rotation_block(errs: list[Array], prefix: str = "") -> dict[str, Any]:
    """``rotation_error_deg_median/p95`` and the per-axis figures from (3,) error vectors
    [rad] and total angles."""
    out: dict[str, Any] = {}
    if errs:
        E = np.degrees(np.asarray([e[0] for e in errs]))
        A = np.degrees(np.asarray([e[1] for e in errs]))
    else:
        E, A = np.zeros((0, 3)), np.zeros(0)
    s = _stats(list(A))
    out[f"{prefix}rotation_error_deg_median"] = s["median"]
    out[f"{prefix}rotation_error_deg_p95"] = s["p95"]
    out[f"{prefix}rotation_error_deg_per_axis"] = {
        ax: _stats(list(E[:, k])) for k, ax in enumerate("xyz")
    }
    return out


def _rot_err(R_true: Array, R_est: Array) -> tuple[Array, float]:
    rel = R_true.T @ R_est
    ang = float(np.arccos(np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0)))
    return rotation_error_axes(R_true, R_est), ang


def _degenerate(leds: Array) -> bool:
    """Fewer than 3 LEDs, or all within 1 mm of a line: no pose by any method."""
    if len(leds) < 3:
        return True
    return bool(np.linalg.svd(leds - leds.mean(0), compute_uv=False)[1] < 1e-3)


def make_poses(
    rig, markers, n: int, rng: np.random.Generator, max_tilt: float, distance=(0.3, 0.8)
):
    """``n`` (marker index, T_cam_marker) with all LEDs inside both images."""
    table = marker_table(markers)
    out = []
    w, h = rig.left.image_size
    while len(out) < n:
        c = int(rng.integers(len(markers)))
        u, v = rng.uniform(0.12 * w, 0.88 * w), rng.uniform(0.12 * h, 0.88 * h)
        ray = np.asarray(rig.left.rays(np.array([[u, v]])))[0]
        R = view_frames(ray[None])[0] @ R_VIEW_FACING @ random_rotations(rng, 1, max_tilt)[0]
        leds = table.leds[c][table.valid[c]]
        t = rng.uniform(*distance) * ray - R @ leds.mean(0)
        p = leds @ R.T + t
        pl, pr = rig.project(p)
        if rig.left.in_image(pl, 8).all() and rig.right.in_image(pr, 8).all():
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, t
            out.append((c, T))
    return out


def run_benchmark(
    recognizer=None,
    frames: int = 300,
    seed: int = 20240,
    stray: int = 2,
    hidden_fraction: float = 0.5,
    centroid_noise_px: float = 0.1,
    max_tilt: float = np.radians(55.0),
    progress: bool = False,
) -> dict[str, Any]:
    """Run the benchmark (see the module docstring); returns the JSON-ready dict."""
    from tqdm import tqdm

    from navigation.markers.geometry import default_markers
    from navigation.markers.identify.identifier import identify_markers
    from navigation.neural.identify import NeuralIdentifyConfig, identify_neural
    from navigation.neural.recognizer import NeuralRecognizer
    from navigation.sim.camera import SimulatedStereoCamera
    from navigation.vision.blobs import detect_blobs
    from navigation.vision.camera import bumblebee2
    from navigation.vision.stereo import match_and_triangulate

    rec = recognizer or NeuralRecognizer.load()
    markers = default_markers()
    rec.check_markers(markers)
    rig = bumblebee2()
    sim = SimulatedStereoCamera(rig, seed=seed)
    rng = np.random.default_rng(seed)
    table = marker_table(markers)
    poses = make_poses(rig, markers, frames, rng, max_tilt)
    ncfg = NeuralIdentifyConfig(monocular=False)
    res: dict[str, dict[str, list]] = {
        k: {
            "ok": [],
            "wrong": [],
            "hidden": [],
            "rot": [],
            "raw": [],
            "pos": [],
            "us": [],
            "cong_wrong": [],
        }
        for k in ("geometric", "neural", "monocular")
    }
    mono_depth, mono_lat, mono_sig, mono_amb = [], [], [], []
    n_congruent = 0
    # warm-up (imports, caches, torch's first call)
    warm = sim.render(markers[0].leds @ poses[0][1][:3, :3].T + poses[0][1][:3, 3])
    bl, br = detect_blobs(warm.left).centroids, detect_blobs(warm.right).centroids
    pts = match_and_triangulate(rig, bl, br)
    identify_markers(pts.points, markers)
    identify_neural(rec, rig, bl, br, pts, config=ncfg)
    for c, T in tqdm(poses, desc="bench recognizer", disable=not progress):
        m = markers[c]
        leds_cam = m.leds @ T[:3, :3].T + T[:3, 3]
        normals = np.tile(T[:3, :3] @ m.normal, (len(m.leds), 1))
        occ = np.zeros(len(m.leds), dtype=bool)
        if rng.random() < hidden_fraction:
            occ[rng.integers(len(m.leds))] = True
        vis = sim.render_points(leds_cam, normals, occ)
        frame = sim.render(leds_cam, normals, occ, stray=stray)
        bl = detect_blobs(frame.left).centroids
        br = detect_blobs(frame.right).centroids
        bl = bl + rng.normal(scale=centroid_noise_px, size=bl.shape)
        br = br + rng.normal(scale=centroid_noise_px, size=br.shape)
        pts = match_and_triangulate(rig, bl, br)
        both = vis.visible_left & vis.visible_right
        bits_stereo = int(sum(1 << i for i in np.flatnonzero(both)))
        bits_left = int(sum(1 << i for i in np.flatnonzero(vis.visible_left)))
        cong = bool(table.congruent[c, bits_stereo]) or _degenerate(m.leds[both])
        cong_left = bool(table.congruent[c, bits_left]) or _degenerate(m.leds[vis.visible_left])
        n_congruent += cong
        # geometric
        t0 = time.perf_counter()
        geo = identify_markers(pts.points, markers)
        res["geometric"]["us"].append((time.perf_counter() - t0) * 1e6)
        geo_by = {p.name: p for p in geo}
        # neural (stereo)
        t0 = time.perf_counter()
        nn = identify_neural(rec, rig, bl, br, pts, config=ncfg)
        res["neural"]["us"].append((time.perf_counter() - t0) * 1e6)
        for key, by in (("geometric", geo_by), ("neural", nn.poses)):
            posed = {n for n, p in by.items() if p.has_pose}
            r = res[key]
            right = posed == {m.name}
            wrong = bool(posed - {m.name})
            if cong:
                r["cong_wrong"].append(wrong)
                continue
            r["ok"].append(right)
            r["wrong"].append(wrong)
            r["hidden"].append(int(len(m.leds) - both.sum()))
            if m.name in posed:
                Te = by[m.name].T_cam_marker
                r["rot"].append(_rot_err(T[:3, :3], Te[:3, :3]))
                r["pos"].append(1e3 * float(np.linalg.norm(Te[:3, 3] - T[:3, 3])))
        if not cong and m.name in nn.candidates:
            cand = nn.candidates[m.name]
            R_raw = cand.R_cam_marker
            if nn.camera[m.name] == "right":
                R_raw = rig.T_cam_right[:3, :3] @ R_raw
            res["neural"]["raw"].append(_rot_err(T[:3, :3], R_raw))
        # monocular: the left camera alone
        t0 = time.perf_counter()
        ests = monocular_poses(rec, rig.left, bl)
        res["monocular"]["us"].append((time.perf_counter() - t0) * 1e6)
        posed = {n for n, e in ests.items() if e.pose.has_pose}
        r = res["monocular"]
        mono_amb.append(any(e.pose.status.value == "ambiguous" for e in ests.values()))
        if cong_left:
            r["cong_wrong"].append(bool(posed - {m.name}))
            continue
        r["ok"].append(posed == {m.name})
        r["wrong"].append(bool(posed - {m.name}))
        r["hidden"].append(int(len(m.leds) - vis.visible_left.sum()))
        if m.name in posed:
            e = ests[m.name]
            Te = e.pose.T_cam_marker
            r["rot"].append(_rot_err(T[:3, :3], Te[:3, :3]))
            d = Te[:3, 3] - T[:3, 3]
            u = T[:3, 3] / np.linalg.norm(T[:3, 3])
            r["pos"].append(1e3 * float(np.linalg.norm(d)))
            mono_depth.append(1e3 * abs(float(d @ u)))
            mono_lat.append(1e3 * float(np.linalg.norm(d - (d @ u) * u)))
            mono_sig.append(1e3 * e.solution.depth_sigma)
            r["raw"].append(_rot_err(T[:3, :3], e.candidate.R_cam_marker))

    def block(key: str) -> dict[str, Any]:
        r = res[key]
        out: dict[str, Any] = {
            "class_accuracy": float(np.mean(r["ok"])) if r["ok"] else float("nan"),
            "wrong_marker_rate": float(np.mean(r["wrong"])) if r["wrong"] else float("nan"),
            "frames": len(r["ok"]),
        }
        one = np.asarray(r["hidden"]) == 1
        ok = np.asarray(r["ok"], dtype=bool)
        out["one_led_hidden"] = {
            "class_accuracy": float(ok[one].mean()) if one.any() else float("nan"),
            "frames": int(one.sum()),
        }
        out.update(_rotation_block(r["rot"]))
        out["position_error_mm_median"] = _stats(r["pos"])["median"]
        out["position_error_mm_p95"] = _stats(r["pos"])["p95"]
        if r["raw"]:
            out.update(_rotation_block(r["raw"], "raw_"))
        out["us_per_marker"] = float(np.median(r["us"]))
        out["congruent_views"] = {
            "frames": len(r["cong_wrong"]),
            "wrong_marker_rate": float(np.mean(r["cong_wrong"])) if r["cong_wrong"] else 0.0,
        }
        return out

    mono = block("monocular")
    mono["depth_error_mm_median"] = _stats(mono_depth)["median"]
    mono["lateral_error_mm_median"] = _stats(mono_lat)["median"]
    mono["expected_depth_sigma_mm_median"] = _stats(mono_sig)["median"]
    mono["ambiguous_rate"] = float(np.mean(mono_amb)) if mono_amb else float("nan")
    return {
        "frames": frames,
        "seed": seed,
        "stray_per_image": stray,
        "hidden_led_fraction": hidden_fraction,
        "centroid_noise_px": centroid_noise_px,
        "max_tilt_deg": float(np.degrees(max_tilt)),
        "congruent_frames": n_congruent,
        "weights": str(getattr(rec, "path", "")),
        "neural": block("neural"),
        "geometric": block("geometric"),
        "monocular": mono,
    }


def single_view_ambiguity(
    recognizer,
    camera,
    n: int = 1000,
    seed: int = 777,
    bands_deg: Sequence[float] = (0.0, 30.0, 45.0, 60.0),
) -> dict[str, Any]:
    """One camera, one LED hidden: the network's class accuracy next to the maximum-likelihood
    classifier's (:func:`navigation.neural.ambiguity.ml_confusion`) on the same held-out views,
    and how many of those views are twinned (no recognizer can be sure of them).

    ``n`` random views (:func:`~navigation.neural.dataset.marker_samples`, tilt ≤ 60°, 0.3–0.8
    m, 0.03–0.3 px noise, no strays) of the recognizer's markers; the views congruent in 3-D
    to another marker's are left out (no method, stereo included, can tell those).  Returns
    ``views``, ``network_class_accuracy``, ``ml_class_accuracy`` (flat pose prior),
    ``twinned_fraction`` (an alternative < 10× less likely), ``network_on_untwinned`` (network
    accuracy on the other views) and the same per tilt band
    ``by_tilt_deg`` (``"0-30"`` …, tilt of the LED normal from the line of sight [deg])."""
    from navigation.neural.ambiguity import hypotheses, ml_confusion
    from navigation.neural.candidates import run_model
    from navigation.neural.dataset import marker_samples

    markers = recognizer.markers
    s = marker_samples(markers, camera, np.random.default_rng(seed), n, hidden=1, strays=0)
    s = s.subset(~s.congruent & (s.marker >= 0))
    tilt = np.degrees(np.arccos(np.clip(-s.R_view_marker[:, 2, 2], -1.0, 1.0)))
    right = run_model(recognizer.model, s.q, s.mask).class_prob.argmax(1) == s.cls
    table = hypotheses(markers, int(s.mask.sum(1).max()))
    readable = np.ones(len(s), dtype=bool)
    twin = np.zeros(len(s), dtype=bool)
    for i in range(len(s)):
        m = s.mask[i]
        if m.sum() != table.leds.shape[1]:
            continue  # an LED lost at the image border: not this analysis
        c = ml_confusion(
            camera, markers, s.px[i][m], int(s.marker[i]), s.led[i][m], float(s.noise_px[i]),
            table=table,
        )  # fmt: skip
        readable[i], twin[i] = not c.confused, c.twinned()

    def figures(sel: Array) -> dict[str, Any]:
        return {
            "views": int(sel.sum()),
            "network_class_accuracy": float(right[sel].mean()) if sel.any() else float("nan"),
            "ml_class_accuracy": float(readable[sel].mean()) if sel.any() else float("nan"),
            "twinned_fraction": float(twin[sel].mean()) if sel.any() else float("nan"),
            "network_on_untwinned": (
                float(right[sel & ~twin].mean()) if (sel & ~twin).any() else float("nan")
            ),
        }

    out = figures(np.ones(len(s), dtype=bool))
    out["by_tilt_deg"] = {
        f"{lo:g}-{hi:g}": figures((tilt > lo) & (tilt <= hi)) for lo, hi in pairwise(bands_deg)
    }
    return out
