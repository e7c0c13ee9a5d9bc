"""The tracker's tracking mode: windows around the predicted LED images (as commercial
optical trackers do), with the full-frame search on loss.

Once a marker is tracked, where its LEDs will image in the next frame is known to a few
pixels; searching the whole image and identifying the marker again among every point is
the acquisition's job, not the tracking's.  Per frame, for the markers posed in a recent
frame (the *tracked* ones, last pose at most ``max_age_s`` old):

1. **Prediction.**  Each marker's pose at the frame's time, at constant velocity from its
   last two poses (translation and rotation, :func:`predict_poses`; its last pose alone
   when it has no earlier one).  Its LEDs are projected with the rig into both images.
2. **Windows.**  Per marker and image, the box of its predicted LED images padded by a
   margin ``blob_px + f·(speed_m_s·Δt + angular_speed_rad_s·Δt·r)/Z`` [px]: the largest
   motion not predicted in the time Δt since its last pose (``r`` its LEDs' largest
   distance from their centroid, ``Z`` its nearest LED's depth) plus a spot's radius.
   Windows closer than the morphology's reach are merged
   (:func:`navigation.vision.windows.clip_windows`).
3. **Detection** inside the windows only (:func:`navigation.vision.windows.detect_blobs_windows`:
   the full frame's centroids exactly, spots cut by a window edge dropped).
4. **Association.**  Each predicted LED takes its nearest spot; the marker's shift is the
   median of those offsets (a stray near one LED does not move it); every LED then takes
   the spot within ``match_px`` of its shifted prediction, if exactly one is there.  A spot
   claimed by two LEDs is given to none.  Left/right pairs must meet the epipolar
   tolerance and the depth range, then are triangulated.
5. **Verification** with the identification's own fit and gates
   (:func:`navigation.markers.identify.verify.verify`, with the priors: ``prior_min_leds``
   for a consistent pose, the retry without the worst LED) and the prior's motion bound.

Any tracked marker failing (an LED cut, too few LEDs, a gate, a suspect point — a spot
whose shape differs between the images) is a **loss**: :meth:`WindowedTracking.track`
returns ``None`` and the tracker searches the full frame, the same frame.  Markers not
tracked are not looked for here: a **periodic full search** every ``full_every`` frames
acquires new markers (and sees every stray), so a marker entering the view is found within
``full_every`` frames (0.25 s at 48 Hz with the default 12).  Results stay those of the
full-frame path: the same centroids, the same gates, the same refit (the tracker's).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import NamedTuple

import cv2
import numpy as np

from navigation.markers.batch_fit import BatchFit, batch_rigid_fit
from navigation.markers.geometry import MarkerGeometry
from navigation.markers.identify.config import IdentifyConfig
from navigation.markers.identify.tables import MarkerTables
from navigation.markers.pose import MarkerPose, MarkerStatus
from navigation.tracking.pose_refine import RayNoise, gauss_newton
from navigation.tracking.window_predict import WindowConfig, predict_poses
from navigation.vision.blob_config import BlobConfig, Blobs
from navigation.vision.camera import StereoRig
from navigation.vision.frames import StereoFrame
from navigation.vision.stereo import StereoPoints, points_from_rectified, rectified_pixels
from navigation.vision.windows import clip_windows, detect_blobs_windows
from planning.se3 import Array


class WindowedFrame(NamedTuple):
    """One frame tracked in windows: poses (marker order), point indices, the points and
    the windows' blobs (as :class:`~navigation.tracking.tracker.TrackingResult` wants)."""

    poses: list[MarkerPose]
    point_index: list[tuple[int, ...]]
    points: StereoPoints
    blobs: tuple[Blobs, Blobs]
    windows: tuple[np.ndarray, np.ndarray]


class _Set(NamedTuple):
    """Per-marker tables of one set of tracked markers (cached by the set)."""

    hj: np.ndarray  # (J,) marker indices
    model: Array  # (J, n, 3) LEDs in the marker frame, zero where padded
    box_model: Array  # (J, n, 3) the same, padded rows repeating LED 0 (for the boxes)
    valid: np.ndarray  # (J, n) LED rows that exist
    n_leds: np.ndarray  # (J,)
    radius: Array  # (J,) largest LED distance from the LEDs' centroid [m]
    normals: Array  # (J, 3) normals in the marker frame (zero: none)
    has_normal: np.ndarray  # (J,)
    fragile: np.ndarray  # (J, 2**n) the identification's fragile subsets
    jac: Array  # (J, n, 3, 6) Gauss–Newton Jacobian buffer


class WindowedTracking:
    """The tracking mode of one :class:`~navigation.tracking.tracker.Tracker` (module
    docstring): ``rig``, ``markers``, the identification's ``marker_tables`` and
    ``identify`` configuration (its noise model the rig's, its gates), the refit's
    ``noise`` and ``iterations``, the tracker's blob, epipolar and depth settings."""

    def __init__(
        self,
        rig: StereoRig,
        markers: Sequence[MarkerGeometry],
        marker_tables: MarkerTables,
        identify: IdentifyConfig,
        config: WindowConfig,
        blob: BlobConfig,
        epipolar_tol_px: float,
        depth_range: tuple[float, float],
        noise: RayNoise,
        iterations: int,
    ) -> None:
        self.rig = rig
        self.markers = list(markers)
        self.names = [m.name for m in self.markers]
        self.mt = marker_tables
        self.identify = identify
        self.config = config
        self.blob = blob
        self.noise = noise
        #: the refit's Gauss–Newton steps from the SVD pose, as the full path's
        self.iterations = int(iterations)
        self.epipolar_tol_px = float(epipolar_tol_px)
        fb = rig.rectification.fb
        z0, z1 = depth_range
        self.d_lo, self.d_hi = sorted((fb / z1, fb / z0))
        self.f = float(rig.left.fx)
        self.image_size = tuple(rig.left.image_size)
        self.pad = blob.reach + 1
        self.frames_since_full = 0
        n = self.identify.noise
        k2 = (n.centroid_noise_px / n.focal_px) ** 2
        self._s2_coef = (2.0 * k2 / n.baseline_m**2, 2.0 * k2, 3.0 * n.led_tolerance_m**2)
        self._rig_center = np.asarray(n.rig_center, dtype=np.float64)
        self._left = (rig.left.K.copy(), rig.left.dist.copy())
        R = np.asarray(rig.R, dtype=np.float64)
        self._right = (
            cv2.Rodrigues(R)[0],
            np.asarray(rig.T, dtype=np.float64).reshape(3).copy(),
            rig.right.K.copy(),
            rig.right.dist.copy(),
        )
        self._zero3 = np.zeros(3)
        self._sets: dict[tuple[int, ...], _Set] = {}

    def _set(self, hj: tuple[int, ...]) -> _Set:
        got = self._sets.get(hj)
        if got is None:
            mt = self.mt
            h = np.asarray(hj, dtype=np.intp)
            model = np.array(mt.leds[h])
            box = model.copy()
            valid = np.array(mt.valid[h])
            box[~valid] = np.repeat(model[:, :1], mt.n_max, axis=1)[~valid]
            radius = np.array(
                [
                    float(np.linalg.norm(m.leds - m.leds.mean(axis=0), axis=1).max())
                    for m in (self.markers[j] for j in hj)
                ]
            )
            jac = np.zeros((len(h), mt.n_max, 3, 6))
            jac[..., 3:] = np.eye(3)
            if len(self._sets) > 256:
                self._sets.clear()
            got = self._sets[hj] = _Set(
                h,
                model,
                box,
                valid,
                np.array(mt.n_leds[h]),
                radius,
                np.array(mt.normals[h]),
                np.array(mt.has_normal[h]),
                np.array(mt.fragile[h]),
                jac,
            )
        return got

    def due_full(self) -> bool:
        """Whether the periodic full search is due for the next frame."""
        return self.frames_since_full + 1 >= self.config.full_every

    def full_done(self) -> None:
        """A full search ran: the periodic count starts again."""
        self.frames_since_full = 0

    def tracked(self, last: Mapping[str, tuple[Array, float]], timestamp: float) -> list[int]:
        """Indices of the markers tracked at ``timestamp`` (last pose at most
        ``max_age_s`` old, not in the future)."""
        out = []
        for j, name in enumerate(self.names):
            hit = last.get(name)
            if hit is not None and 0.0 <= timestamp - hit[1] <= self.config.max_age_s:
                out.append(j)
        return out

    def track(
        self,
        frame: StereoFrame,
        hj: Sequence[int],
        last: Mapping[str, tuple[Array, float]],
        prev: Mapping[str, tuple[Array, float]],
        suspect: Callable[[Blobs, Blobs, StereoPoints], np.ndarray],
    ) -> WindowedFrame | None:
        """Track the markers ``hj`` (indices, :meth:`tracked`) of ``frame`` in windows;
        ``None`` on a loss (the caller searches the full frame).  ``last`` / ``prev``: name →
        (pose, time) of the last two poses; ``suspect(left, right, points)`` → (K,) bools
        (the tracker's merged-spot test).  The poses returned are refitted already (the
        refit's Gauss–Newton from the prediction) and gated as the identification's."""
        cfg, icfg = self.config, self.identify
        t = frame.timestamp
        st = self._set(tuple(hj))
        J, n = st.valid.shape
        T_last = np.empty((J, 4, 4))
        T_prev = np.empty((J, 4, 4))
        times = np.full((2, J), np.nan)
        for k, j in enumerate(hj):
            name = self.names[j]
            T_last[k], times[0, k] = last[name]
            p = prev.get(name)
            if p is None:
                T_prev[k] = T_last[k]
            else:
                T_prev[k], times[1, k] = p
        T = predict_poses(T_last, times[0], T_prev, times[1], t)
        # --- predicted LED images and the windows around them ---
        X = st.box_model @ T[:, :3, :3].transpose(0, 2, 1) + T[:, None, :3, 3]  # (J, n, 3)
        z = X[..., 2].min(axis=1)
        if z.min() <= 0.05:
            return None
        pts = X.reshape(-1, 1, 3)
        pl = cv2.projectPoints(pts, self._zero3, self._zero3, *self._left)[0].reshape(J, n, 2)
        pr = cv2.projectPoints(pts, *self._right)[0].reshape(J, n, 2)
        dt = np.maximum(t - times[0], 0.0)
        margin = (
            cfg.blob_px + self.f * dt * (cfg.speed_m_s + cfg.angular_speed_rad_s * st.radius) / z
        )
        m2 = margin[:, None]
        wins = [
            clip_windows(
                np.hstack([p.min(axis=1) - m2, p.max(axis=1) + m2]), self.image_size, self.pad
            )
            for p in (pl, pr)
        ]
        left, right = detect_blobs_windows(frame.left, frame.right, (wins[0], wins[1]), self.blob)
        if left.count == 0 or right.count == 0:
            return None
        # --- association, pairs, triangulation ---
        li, ri = self._associate(
            np.stack([pl, pr]), st.valid, margin, left.centroids, right.centroids
        )
        pair = (li >= 0) & (ri >= 0)
        rows = pair.ravel().nonzero()[0]
        a = li.ravel().take(rows)
        b = ri.ravel().take(rows)
        rl, rr = rectified_pixels(self.rig, left.centroids, right.centroids)
        rl, rr = rl[a], rr[b]
        disp = rl[:, 0] - rr[:, 0]
        good = (np.abs(rl[:, 1] - rr[:, 1]) <= self.epipolar_tol_px) & (
            (disp >= self.d_lo) & (disp <= self.d_hi)
        )
        if not good.all():
            a, b, rows, rl, rr = a[good], b[good], rows[good], rl[good], rr[good]
        P, err = points_from_rectified(self.rig, rl, rr)
        points = StereoPoints(P, err, a, b)
        used = np.zeros(J * n, dtype=bool)
        # a suspect point (a spot merged with a stray) is its LED's but never poses it
        used[rows[~suspect(left, right, points)]] = True
        used = used.reshape(J, n)
        count = used.sum(axis=1)
        need = min(icfg.min_leds, icfg.prior_min_leds)
        if (count < need).any():
            return None
        corr = np.zeros(J * n, dtype=np.intp)
        corr[rows] = np.arange(len(rows))
        corr = corr.reshape(J, n)
        # --- the identification's fit and gates, then the full path's refit ---
        meas = P[corr]  # (J, n, 3); unused rows: any point, with zero weight
        age = t - times[0]
        for attempt in range(2):
            f = batch_rigid_fit(st.model, meas, used.astype(np.float64))
            ok, chi2 = self._gates(st, f, meas, used, count, T_last, age)
            if ok.all():
                break
            # as the identification: a failing fit retried once without its worst LED
            retry = ~ok & (count > need)
            if attempt or (~ok & ~retry).any():
                return None
            worst = chi2.argmax(axis=1)
            used[retry.nonzero()[0], worst[retry]] = False
            count = used.sum(axis=1)
        # the refit of the full path (PoseRefiner), from the same SVD pose on the same points
        T0 = np.empty((J, 4, 4))
        T0[:, :3, :3] = f.R
        T0[:, :3, 3] = f.t
        T0[:, 3] = (0.0, 0.0, 0.0, 1.0)
        W = self.noise.weights(meas) * used[..., None, None]
        Tf, res = gauss_newton(T0, st.model, meas, W, self.iterations, st.jac)
        sq = (res * res).sum(axis=2) * used
        rms = np.sqrt(sq.sum(axis=1) / count).tolist()
        poses = [MarkerPose.missing(m.name, t) for m in self.markers]
        index: list[tuple[int, ...]] = [() for _ in self.markers]
        used_l = used.tolist()
        corr_l = corr.tolist()
        for k, j in enumerate(hj):
            m = self.markers[j]
            leds = tuple(i for i, u in enumerate(used_l[k]) if u)
            status = MarkerStatus.OK if len(leds) == m.n_leds else MarkerStatus.PARTIAL
            poses[j] = MarkerPose(m.name, status, Tf[k], rms[k], leds, t)
            index[j] = tuple(corr_l[k][i] for i in leds)
        self.frames_since_full += 1
        return WindowedFrame(poses, index, points, (left, right), (wins[0], wins[1]))

    def _gates(
        self,
        st: _Set,
        f: BatchFit,
        meas: Array,
        used: np.ndarray,
        count: np.ndarray,
        T_last: Array,
        age: Array,
    ) -> tuple[np.ndarray, Array]:
        """(J,) whether each SVD fit ``f`` passes the gates of
        :func:`navigation.markers.identify.verify.gate` with its prior (the motion bound of
        :mod:`navigation.markers.identify.prior` from the last pose ``T_last`` (J, 4, 4),
        ``age`` (J,) [s]: the fewest LEDs ``prior_min_leds``), and (J, n) each LED's χ²
        (its residual over its point's total variance; 0 for the LEDs not used)."""
        icfg = self.identify
        dtn = np.sqrt(((f.t - T_last[:, :3, 3]) ** 2).sum(axis=1))
        cos = (np.einsum("jik,jik->j", T_last[:, :3, :3], f.R) - 1.0) * 0.5
        max_dt = icfg.prior_translation_m + icfg.prior_speed_m_s * age
        ang = np.minimum(icfg.prior_rotation_rad + icfg.prior_angular_speed_rad_s * age, np.pi)
        ok = (dtn <= max_dt) & (cos >= np.cos(ang))
        a, b, c = self._s2_coef
        z2 = ((meas - self._rig_center) ** 2).sum(axis=2)
        r2 = (f.residuals**2).sum(axis=2) * used
        chi2 = r2 / (z2 * z2 * a + z2 * b + c)
        cnt = count.astype(np.float64)
        ok &= chi2.sum(axis=1) <= icfg.max_nrms**2 * cnt
        ok &= chi2.max(axis=1) <= np.where(count <= 3, icfg.max_chi_3, icfg.max_chi) ** 2
        ok &= f.rms <= icfg.rms_abs_max_m
        ok &= f.sv[:, 1] > icfg.collinear_ratio * f.sv[:, 0]
        if icfg.reject_fragile:
            ok &= ~st.fragile[np.arange(len(count)), used @ self.mt.bits]
        if st.has_normal.any():
            n_cam = (f.R @ st.normals[:, :, None])[:, :, 0]
            facing = -(n_cam * f.centroid).sum(axis=1)
            limit = icfg.min_facing_cos * np.sqrt((f.centroid**2).sum(axis=1))
            ok &= ~st.has_normal | (facing > limit)
        return ok, chi2

    def _associate(
        self, pred: Array, valid: np.ndarray, margin: Array, left: Array, right: Array
    ) -> np.ndarray:
        """(2, J, n) spot index in the left / right image of each predicted LED image
        ``pred`` (2, J, n, 2), −1 for none (module docstring, step 4); both images in one
        batch (the shorter spot list padded with far points)."""
        _, J, n = pred.shape[:3]
        L = J * n
        nb = max(len(left), len(right))
        cen = np.full((2, nb, 2), 1e9)
        cen[0, : len(left)] = left
        cen[1, : len(right)] = right
        p = pred.reshape(2, L, 2)
        d = p[:, :, None, :] - cen[:, None]
        d2 = np.einsum("slbk,slbk->slb", d, d)  # (2, L, B)
        near = d2.argmin(axis=2)
        best = d2[_SIDES, _LEDS[:, :L], near]
        ok = (best <= np.repeat(margin * margin, n)) & valid.reshape(-1)
        # the marker's shift: the median offset of its LEDs' nearest spots
        off = np.where(ok[..., None], cen[_SIDES, near] - p, np.nan).reshape(2, J, n, 2)
        srt = np.sort(off, axis=2)  # NaN last
        cnt = ok.reshape(2, J, n).sum(axis=2)
        j_ = _LEDS[:, :J]
        med = 0.5 * (srt[_SIDES, j_, (np.maximum(cnt, 1) - 1) // 2] + srt[_SIDES, j_, cnt // 2])
        dev = off - med[:, :, None, :]
        ok &= (np.einsum("sjnk,sjnk->sjn", dev, dev) <= self.config.blob_px**2).reshape(2, L)
        if nb > 1:  # and the nearest clearly nearer than the next
            second = np.partition(d2, 1, axis=2)[..., 1]
            lim = np.sqrt(best) + self.config.match_px
            ok &= second >= lim * lim
        # a spot claimed by two LEDs goes to none
        key = near + _OFFSET * nb
        counts = np.bincount(key[ok], minlength=2 * nb)
        ok &= counts[key] == 1
        return np.where(ok, near, -1).reshape(2, J, n)


_SIDES = np.arange(2)[:, None]
_LEDS = np.arange(4096)[None, :]
_OFFSET = np.array([[0], [1]])


__all__ = ["WindowConfig", "WindowedFrame", "WindowedTracking", "predict_poses"]
