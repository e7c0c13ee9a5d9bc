"""The tracker's tracking mode: windows around the predicted LED images (as commercial
optical trackers do), with the full-frame search on loss.

Once a marker is tracked, where its LEDs will image in the next frame is known to a few
pixels; searching the whole image and identifying the marker again among every point is
the acquisition's job, not the tracking's.  Per frame, for the markers posed in a recent
frame (the *tracked* ones, last pose at most ``max_age_s`` old):

1. **Prediction.**  Each marker's pose at the frame's time, at constant velocity from its
   last two poses (translation and rotation, :func:`predict_poses`; its last pose alone
   when it has no earlier one, or when the last pose was a re-acquisition beyond the
   motion bound of the one before — a jump, not a velocity:
   :meth:`~navigation.tracking.tracker.Tracker._remember`).  Its LEDs are projected
   with the rig into both images.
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

A tracked marker not found in its windows (fewer than the fewest LEDs paired: it was
hidden, or moved beyond its margin) is a **loss**: :meth:`WindowedTracking.track`
lists it in :attr:`WindowedFrame.lost` (``None`` when no marker is found at all) and the
tracker searches the full frame, the same frame, for the markers not found — those found
keep their windowed poses and their spots, and only the rest of the frame's spots are
matched and identified (:meth:`~navigation.tracking.tracker.Tracker.process`).  A marker that
*is* there — enough of its LEDs paired in its windows — but whose spots then fail (a
suspect point: a spot whose shape differs between the images, a stray merged with it; a
gate) is reported missing in this frame, the others tracked: the full frame has the same
spots, and searching it for such a marker rarely found it (the benchmark's 12 markers
among 50 strays: 88.5 % of the markers identified instead of 88.75 %, with 28 % of the
frames searched in full instead of 65 %).  So is, while every marker is tracked, one
whose LEDs are given a spot in both images but whose pairs then fail the epipolar
tolerance (a stray merged into an LED's spot moves its centroid by 1.5–7 px in one
image; the same 12 markers among 50 strays, 60 frames: 10 of 10 such markers not found
by the full search either, 10 frames searched in full instead of 16); while a marker is
not tracked, such a frame is still searched in full, the search that may acquire it
(without this exception: 9 full frames, but 0.908 of the markers identified instead of
0.917, the untracked ones acquired later, at the periodic search).  Markers
not tracked are not looked for here: a **periodic full search** every ``full_every`` frames
(after the windows, as on a loss) acquires new markers and sees every stray, so a marker
entering the view is found within
``full_every`` frames (0.25 s at 48 Hz with the default 12).  Results stay those of the
full-frame path: the same centroids, the same gates, the same refit (the tracker's).

With numba (the ``speed`` extra) steps 1–5 run as a few compiled calls
(:mod:`navigation.tracking.window_kernels`, :func:`navigation.vision.kernels.window_blobs`)
with the same results; ``DENTNAV_KERNELS=numpy`` or
:func:`navigation.vision.kernels.set_backend` selects the numpy path.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import NamedTuple

import cv2
import numpy as np

from navigation.markers.geometry import MarkerGeometry
from navigation.markers.identify.config import IdentifyConfig
from navigation.markers.identify.tables import MarkerTables
from navigation.markers.pose import MarkerPose, MarkerStatus
from navigation.tracking import fit_kernels, window_kernels
from navigation.tracking.pose_refine import RayNoise, gauss_newton
from navigation.tracking.window_fit import FitCache, GateTables, fit, gates
from navigation.tracking.window_match import StereoPairs, associate
from navigation.tracking.window_predict import WindowConfig, extrapolate, predict_poses
from navigation.vision import blob_kernels, kernels
from navigation.vision.blob_config import BlobConfig, Blobs
from navigation.vision.camera import StereoRig
from navigation.vision.frames import StereoFrame
from navigation.vision.stereo import StereoPoints, points_from_rectified
from navigation.vision.windows import clip_windows, detect_in_windows
from planning.se3 import Array


class WindowedFrame(NamedTuple):
    """One frame tracked in windows: poses (marker order), point indices, the points and
    the windows' blobs (as :class:`~navigation.tracking.tracker.TrackingResult` wants)."""

    poses: list[MarkerPose]
    point_index: list[tuple[int, ...]]
    points: StereoPoints
    blobs: tuple[Blobs, Blobs]
    windows: tuple[np.ndarray, np.ndarray]
    lost: tuple[int, ...] = ()  # tracked markers not found in their windows (missing)


class _Set(NamedTuple):
    """Per-marker tables of one set of tracked markers (cached by the set)."""

    hj: np.ndarray  # (J,) marker indices
    model: Array  # (J, n, 3) LEDs in the marker frame, zero where padded
    box_model: Array  # (J, n, 3) the same, padded rows repeating LED 0 (for the boxes)
    valid: np.ndarray  # (J, n) LED rows that exist
    valid_flat: np.ndarray  # (J·n,)
    motion: Array  # (J,) f·(speed + angular speed · radius) [px·m/s]: the margin's rate
    gate: GateTables  # what the gates read
    jac: Array  # (J, n, 3, 6) Gauss–Newton Jacobian buffer
    markers: list[MarkerGeometry]
    fits: FitCache  # the SVD fit's model side per set of LEDs used
    slot: list[int]  # per known marker its row in the set, −1 when not tracked
    n_leds: list[int]  # (J,) LEDs per marker
    all_leds: list[tuple[int, ...]]  # (J,) every LED index of the marker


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
        self.pairs = StereoPairs(rig, epipolar_tol_px, depth_range)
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
        self._need = min(identify.min_leds, identify.prior_min_leds)
        self._sets: dict[tuple[int, ...], _Set] = {}
        self._compiled = _compiled_constants(rig, self.pairs)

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
            cfg = self.config
            jac = np.zeros((len(h), mt.n_max, 3, 6))
            jac[..., 3:] = np.eye(3)
            normals = np.array(mt.normals[h])
            has_normal = np.array(mt.has_normal[h])
            gate = GateTables(
                np.array(mt.fragile[h]),
                mt.bits,
                normals,
                has_normal,
                bool(has_normal.any()),
                self._s2_coef,
                self._rig_center,
            )
            if len(self._sets) > 256:
                self._sets.clear()
            got = self._sets[hj] = _Set(
                h,
                model,
                box,
                valid,
                valid.reshape(-1).copy(),
                self.f * (cfg.speed_m_s + cfg.angular_speed_rad_s * radius),
                gate,
                jac,
                [self.markers[j] for j in hj],
                FitCache(),
                [hj.index(j) if j in hj else -1 for j in range(len(self.markers))],
                [self.markers[j].n_leds for j in hj],
                [tuple(range(self.markers[j].n_leds)) for j in hj],
            )
        return got

    def _steps_numpy(
        self, frame: StereoFrame, st: _Set, T_last: Array, T_prev: Array, scale: Array, age: Array
    ) -> tuple | None:
        """Steps 1–4 (prediction, windows, detection, association, pairs and points) on the
        numpy path: ``(windows, blobs, rows, a, b, points, errors, seen)`` (``seen`` (J·n,):
        the LEDs given a spot in both images, before the pairs' tests), ``None`` on a loss."""
        cfg = self.config
        J, n = st.valid.shape
        R, tr = extrapolate(T_last, T_prev, scale)
        # --- predicted LED images and the windows around them ---
        X = st.box_model @ R.transpose(0, 2, 1)
        X += tr[:, None, :]
        z = X[..., 2].min(axis=1)
        if z.min() <= 0.05:
            return None
        pts = X.reshape(-1, 1, 3)
        pl = cv2.projectPoints(pts, self._zero3, self._zero3, *self._left)[0]
        pr = cv2.projectPoints(pts, *self._right)[0]
        pred = np.concatenate((pl, pr)).reshape(2, J, n, 2)
        margin = st.motion * np.maximum(age, 0.0) / z
        margin += cfg.blob_px
        m3 = margin[:, None]
        box = np.concatenate((pred.min(axis=2) - m3, pred.max(axis=2) + m3), axis=2).tolist()
        wl = clip_windows(box[0], self.image_size, self.pad)
        wr = clip_windows(box[1], self.image_size, self.pad)
        left, right = detect_in_windows(frame.left, frame.right, wl, wr, self.blob)
        if left.count == 0 or right.count == 0:
            return None
        # --- association, pairs, triangulation ---
        m2 = margin * margin
        lr = associate(
            pred, st.valid_flat, np.repeat(m2, n), left.centroids, right.centroids,
            cfg.blob_px, cfg.match_px,
        ).reshape(2, -1)  # fmt: skip
        seen = (lr[0] >= 0) & (lr[1] >= 0)
        rows = seen.nonzero()[0]
        if len(rows) < self._need:
            return None
        a = lr[0].take(rows)
        b = lr[1].take(rows)
        rl = self.pairs.rectify(left.centroids.take(a, axis=0), 0)
        rr = self.pairs.rectify(right.centroids.take(b, axis=0), 1)
        good = self.pairs.good(rl, rr)
        if not good.all():
            a, b, rows, rl, rr = a[good], b[good], rows[good], rl[good], rr[good]
        P, err = points_from_rectified(self.rig, rl, rr)
        return (wl, wr), (left, right), rows, a, b, P, err, seen

    def _steps_compiled(
        self, frame: StereoFrame, st: _Set, T_last: Array, T_prev: Array, scale: Array, age: Array
    ) -> tuple | None:
        """:meth:`_steps_numpy` in three compiled calls
        (:mod:`navigation.tracking.window_kernels`, :func:`navigation.vision.kernels.window_blobs`);
        the windows as (n, 4) arrays."""
        cfg = self.config
        J, n = st.valid.shape
        W, H = self.image_size
        ok, pred, margin, wins, cnt = window_kernels.predict_windows_kernel(
            T_last, T_prev, scale, age, st.box_model, st.motion, float(cfg.blob_px),
            *self._compiled[0], W, H, self.pad,
        )  # fmt: skip
        if not ok:
            return None
        n_l, n_r = cnt.tolist()
        wl, wr = wins[:n_l], wins[J : J + n_r]
        if n_l + n_r == 0:
            return None
        cen, area, peak, flux, elong, k = blob_kernels.window_blobs(
            frame.left, frame.right, np.concatenate((wl, wr)), n_l, self.blob
        )
        if k == 0 or k == len(area):
            return None
        left = Blobs(cen[:k], area[:k], peak[:k], flux[:k], elong[:k])
        right = Blobs(cen[k:], area[k:], peak[k:], flux[k:], elong[k:])
        m2 = margin * margin
        lr = window_kernels.associate_kernel(
            pred, st.valid_flat, np.repeat(m2, n), left.centroids, right.centroids,
            float(cfg.blob_px), float(cfg.match_px),
        ).reshape(2, -1)  # fmt: skip
        rows, a, b, P, err, n_both = window_kernels.pair_points_kernel(
            lr, left.centroids, right.centroids, *self._compiled[1]
        )
        if n_both < self._need:
            return None
        seen = (lr[0] >= 0) & (lr[1] >= 0)
        return (wl, wr), (left, right), rows, a, b, P, err, seen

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
        ``None`` when none is found (the caller searches the full frame), the markers lost
        in ``lost`` (the caller searches the rest of the frame).  ``last`` / ``prev``: name →
        (pose, time) of the last two poses; ``suspect(left, right, points)`` → (K,) bools
        (the tracker's merged-spot test).  The poses returned are refitted already (the
        refit's Gauss–Newton from the prediction) and gated as the identification's."""
        t = frame.timestamp
        st = self._set(tuple(hj))
        J, n = st.valid.shape
        # --- the last two poses, the prediction (window_predict.predict_poses's) ---
        T_l, T_p, scale, dt = [], [], [], []
        for j in hj:
            name = self.names[j]
            T1, t1 = last[name]
            T_l.append(T1)
            p = prev.get(name)
            if p is not None and p[1] < t1:
                T_p.append(p[0])
                scale.append((t - t1) / (t1 - p[1]))
            else:
                T_p.append(T1)
                scale.append(0.0)
            dt.append(t - t1)
        T_last = np.array(T_l)
        age = np.array(dt)
        need = self._need
        if self._compiled is not None and kernels.enabled():
            got = self._steps_compiled(frame, st, T_last, np.array(T_p), np.array(scale), age)
        else:
            got = self._steps_numpy(frame, st, T_last, np.array(T_p), np.array(scale), age)
        if got is None:
            return None
        (wl, wr), (left, right), rows, a, b, P, err, seen = got
        points = StereoPoints(P, err, a, b)
        used = np.zeros(J * n, dtype=bool)
        used[rows] = True
        # a marker whose LEDs are paired in its windows is there: if its spots then fail
        # (a suspect point, a gate), the full frame has the same spots — it is missing
        soft = used.reshape(J, n).sum(axis=1) >= need
        if len(hj) == len(self.markers):
            # every marker tracked (none for a full search to acquire): one whose LEDs are
            # given a spot in both images is there too when its pairs then fail the
            # epipolar test (a stray merged into a spot moves its centroid)
            soft |= seen.reshape(J, n).sum(axis=1) >= need
        # a suspect point (a spot merged with a stray) is its LED's but never poses it
        used[rows.compress(suspect(left, right, points))] = False
        used = used.reshape(J, n)
        count = used.sum(axis=1)
        alive = count >= need
        if not alive.any():
            return None
        # lost: not found in its windows (hidden, or moved beyond its margin)
        lost = ~(alive | soft)
        corr = np.zeros(J * n, dtype=np.intp)
        corr[rows] = np.arange(len(rows))
        corr = corr.reshape(J, n)
        # --- the identification's fit and gates, then the full path's refit ---
        meas = P[corr]  # (J, n, 3); unused rows: any point, with zero weight
        for attempt in range(2):
            f = fit(st.model, meas, used, st.fits)
            ok, chi2 = gates(self.identify, st.gate, f, meas, used, count, T_last, age)
            ok &= alive
            if ok.all():
                break
            # as the identification: a failing fit retried once without its worst LED
            retry = ~ok & alive & (count > need)
            if attempt or not retry.any():
                break
            worst = chi2.argmax(axis=1)
            used[retry.nonzero()[0], worst[retry]] = False
            count = used.sum(axis=1)
        if not ok.any():
            return None
        # the refit of the full path (PoseRefiner), from the same SVD pose on the same points
        if kernels.enabled():
            Tf, res = fit_kernels.refit(self.noise, f.R, f.t, st.model, meas, used, self.iterations)
        else:
            T0 = np.empty((J, 4, 4))
            T0[:, :3, :3] = f.R
            T0[:, :3, 3] = f.t
            T0[:, 3] = (0.0, 0.0, 0.0, 1.0)
            W = self.noise.weights(meas)
            W *= used[..., None, None]
            Tf, res = gauss_newton(T0, st.model, meas, W, self.iterations, st.jac)
        res *= res
        sq = res.sum(axis=2)
        sq *= used
        rms = np.sqrt(sq.sum(axis=1) / np.maximum(count, 1)).tolist()
        posed = ok.tolist()
        count_l = count.tolist()
        used_l = used.tolist()
        corr_l = corr.tolist()
        names = self.names
        poses: list[MarkerPose] = []
        index: list[tuple[int, ...]] = []
        for j, k in enumerate(st.slot):
            if k < 0 or not posed[k]:  # not tracked, or there but its spots failed
                poses.append(MarkerPose(names[j], _MISSING, None, _NAN, (), t))
                index.append(())
                continue
            if count_l[k] == st.n_leds[k]:
                leds = st.all_leds[k]
                status = MarkerStatus.OK
            else:
                uk = used_l[k]
                leds = tuple([i for i in st.all_leds[k] if uk[i]])
                status = MarkerStatus.PARTIAL
            ck = corr_l[k]
            poses.append(MarkerPose(names[j], status, Tf[k], rms[k], leds, t))
            index.append(tuple([ck[i] for i in leds]))
        self.frames_since_full += 1
        lost_j = tuple(st.hj[lost].tolist()) if lost.any() else ()
        return WindowedFrame(poses, index, points, (left, right), (wl, wr), lost_j)


def _compiled_constants(rig: StereoRig, pairs: StereoPairs) -> tuple | None:
    """The rig's constants for the compiled steps: ``(projection, pairing)`` arguments, or
    ``None`` when the kernels cannot reproduce the rig's ``cv2`` calls (another distortion
    model than 5 coefficients, undistortion criteria other than a fixed count)."""
    if not kernels.HAVE_NUMBA:
        return None
    cams = (rig.left, rig.right)
    for cam in cams:
        if cam.dist.size > 5 or cam.undistort_criteria[0] != cv2.TERM_CRITERIA_COUNT:
            return None
    dist = [np.pad(np.asarray(c.dist, float).reshape(-1), (0, 5 - c.dist.size)) for c in cams]
    R = cv2.Rodrigues(cv2.Rodrigues(np.asarray(rig.R, dtype=np.float64))[0])[0]  # as cv2 has it
    t = np.asarray(rig.T, dtype=np.float64).reshape(3).copy()
    project = (rig.left.K.copy(), dist[0], R, t, rig.right.K.copy(), dist[1])
    rect = rig.rectification
    pair = []
    for side, cam, d in (("left", rig.left, dist[0]), ("right", rig.right, dist[1])):
        K, _, Rr, Pr = rig._rectify_args[side]
        RR = np.asarray(Pr, dtype=np.float64)[:3, :3] @ np.asarray(Rr, dtype=np.float64)
        pair += [K.copy(), d, RR, int(cam.undistort_criteria[1])]
    pair += [int(rect.axis), pairs.tol, float(pairs.d_lo), float(pairs.d_hi), float(rect.fb)]
    pair.append(np.asarray(rect.G, dtype=np.float64).copy())
    return project, tuple(pair)


_MISSING = MarkerStatus.MISSING
_NAN = float("nan")


__all__ = ["WindowConfig", "WindowedFrame", "WindowedTracking", "predict_poses"]
