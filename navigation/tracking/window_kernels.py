"""Compiled kernels of the tracking mode (:mod:`navigation.tracking.windowed`, steps 1–4):
the prediction and the windows, the association of spots to predicted LEDs, the stereo
pairs and their points, each one numba call for every tracked marker (the fits, gates and
refit: :mod:`navigation.tracking.fit_kernels`; the switch and the spot kernels:
:mod:`navigation.vision.kernels`, :mod:`navigation.vision.blob_kernels`).

Each kernel is the arithmetic of its numpy twin, in the same order where it matters:
:func:`predict_windows_kernel` of :func:`navigation.tracking.window_predict.extrapolate`,
``cv2.projectPoints`` and :func:`navigation.vision.windows.clip_windows`;
:func:`associate_kernel` of :func:`navigation.tracking.window_match.associate` (the same
spot indices); :func:`pair_points_kernel` of ``cv2.undistortPoints`` (a fixed count of
iterations), :class:`~navigation.tracking.window_match.StereoPairs` and
:func:`navigation.vision.stereo.points_from_rectified`.  Points agree to rounding (the
tests assert 1e-12 m).
"""

from __future__ import annotations

import numpy as np

from navigation.tracking.fit_kernels import _mm3
from navigation.vision.kernels import jit, register_warm_up

_FAR = 1e9


@jit
def associate_kernel(pred, ok_led, margin2, left, right, blob_px, match_px):
    """:func:`navigation.tracking.window_match.associate` (its arguments, its result)."""
    J = pred.shape[1]
    n = pred.shape[2]
    L = J * n
    nb = max(left.shape[0], right.shape[0])
    out = np.full((2, J, n), -1, np.int64)
    ok = np.zeros(L, np.bool_)
    near = np.zeros(L, np.int64)
    best = np.empty(L)
    second = np.empty(L)
    offx = np.empty(L)
    offy = np.empty(L)
    sx = np.empty(n)
    sy = np.empty(n)
    for s in range(2):
        cen = left if s == 0 else right
        nc = cen.shape[0]
        for li in range(L):
            px = pred[s, li // n, li % n, 0]
            py = pred[s, li // n, li % n, 1]
            b1 = np.inf
            b2 = np.inf
            k1 = 0
            first = True
            for k in range(nb):
                cx = cen[k, 0] if k < nc else _FAR
                cy = cen[k, 1] if k < nc else _FAR
                dx = px - cx
                dy = py - cy
                d2 = dx * dx + dy * dy
                if first or d2 < b1:  # argmin: the first smallest
                    if not first:
                        b2 = b1
                    b1 = d2
                    k1 = k
                    first = False
                elif d2 < b2:
                    b2 = d2
            near[li] = k1
            best[li] = b1
            second[li] = b2
            ok[li] = b1 <= margin2[li] and ok_led[li]
            cx = cen[k1, 0] if k1 < nc else _FAR
            cy = cen[k1, 1] if k1 < nc else _FAR
            offx[li] = cx - px
            offy[li] = cy - py
        # the marker's shift: the median of its LEDs' offsets (per coordinate)
        for j in range(J):
            cnt = 0
            for i in range(n):
                li = j * n + i
                if ok[li]:
                    sx[cnt] = offx[li]
                    sy[cnt] = offy[li]
                    cnt += 1
            if cnt == 0:
                continue  # no LED kept: nothing to test
            srtx = np.sort(sx[:cnt])
            srty = np.sort(sy[:cnt])
            a = (cnt - 1) // 2
            b = cnt // 2
            mx = (srtx[a] + srtx[b]) * 0.5
            my = (srty[a] + srty[b]) * 0.5
            for i in range(n):
                li = j * n + i
                if ok[li]:
                    ex = offx[li] - mx
                    ey = offy[li] - my
                    ok[li] = ex * ex + ey * ey <= blob_px * blob_px
        if nb > 1:  # and the nearest clearly nearer than the next
            for li in range(L):
                if ok[li]:
                    lim = np.sqrt(best[li]) + match_px
                    ok[li] = second[li] >= lim * lim
        # a spot claimed by two LEDs goes to none
        claims = np.zeros(nb, np.int64)
        for li in range(L):
            if ok[li]:
                claims[near[li]] += 1
        for li in range(L):
            if ok[li] and claims[near[li]] == 1:
                out[s, li // n, li % n] = near[li]
    return out


@jit
def _project(X, R, t, K, d, out, s):
    """``cv2.projectPoints`` (5 distortion coefficients, its arithmetic) of the points
    ``X`` (N, 3) moved by ``R``, ``t`` into ``out[s]`` (N, 2)."""
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    k1, k2, p1, p2, k3 = d[0], d[1], d[2], d[3], d[4]
    for i in range(X.shape[0]):
        x = R[0, 0] * X[i, 0] + R[0, 1] * X[i, 1] + R[0, 2] * X[i, 2] + t[0]
        y = R[1, 0] * X[i, 0] + R[1, 1] * X[i, 1] + R[1, 2] * X[i, 2] + t[1]
        z = R[2, 0] * X[i, 0] + R[2, 1] * X[i, 1] + R[2, 2] * X[i, 2] + t[2]
        z = 1.0 / z if z != 0.0 else 1.0
        x *= z
        y *= z
        r2 = x * x + y * y
        r4 = r2 * r2
        r6 = r4 * r2
        a1 = 2 * x * y
        a2 = r2 + 2 * x * x
        a3 = r2 + 2 * y * y
        cdist = 1 + k1 * r2 + k2 * r4 + k3 * r6
        xd = x * cdist + p1 * a1 + p2 * a2
        yd = y * cdist + p1 * a3 + p2 * a1
        out[s, i, 0] = xd * fx + cx
        out[s, i, 1] = yd * fy + cy


@jit
def _merge(r, n, sep):
    """:func:`navigation.vision.windows.merge_windows` of the rows ``r[:n]`` (the same
    pairs merged in the same order): the number of windows left in ``r``."""
    merged = True
    while merged and n > 1:
        merged = False
        for i in range(n):
            for j in range(i + 1, n):
                if (
                    r[i, 0] < r[j, 2] + sep
                    and r[j, 0] < r[i, 2] + sep
                    and r[i, 1] < r[j, 3] + sep
                    and r[j, 1] < r[i, 3] + sep
                ):
                    box = (min(r[i, 0], r[j, 0]), min(r[i, 1], r[j, 1]),
                           max(r[i, 2], r[j, 2]), max(r[i, 3], r[j, 3]))  # fmt: skip
                    m = 0
                    for k in range(n):  # the others in order, then the box
                        if k != i and k != j:
                            r[m] = r[k]
                            m += 1
                    r[m, 0], r[m, 1], r[m, 2], r[m, 3] = box
                    n = m + 1
                    merged = True
                    break
            if merged:
                break
    return n


@jit
def predict_windows_kernel(T_last, T_prev, scale, age, box_model, motion, blob_px,
                           Kl, dl, Rr, tr, Kr, dr, W, H, sep):  # fmt: skip
    """The prediction and the windows of :meth:`WindowedTracking.track` (steps 1–2): each
    marker's pose at constant velocity (:func:`navigation.tracking.window_predict.extrapolate`),
    its LEDs' images (2, J, n, 2) [px], its margin (J,) [px] and the merged, clipped
    windows (left then right rows of ``wins``, ``n_left`` / ``n_right`` of them); ``ok``
    False when a LED lies within 5 cm of the camera plane (the caller's loss)."""
    J, n = box_model.shape[:2]
    pred = np.empty((2, J, n, 2))
    margin = np.empty(J)
    X = np.empty((n, 3))
    I3 = np.eye(3)
    z0 = np.zeros(3)
    ok = True
    for j in range(J):
        Rl = T_last[j, :3, :3]
        D = _mm3(Rl, T_prev[j, :3, :3].T)
        h = 0.5 * scale[j]
        w0 = (D[2, 1] - D[1, 2]) * h
        w1 = (D[0, 2] - D[2, 0]) * h
        w2 = (D[1, 0] - D[0, 1]) * h
        # the Cayley map of w (pose_refine._cayley's arithmetic)
        c0, c1, c2 = 0.5 * w0, 0.5 * w1, 0.5 * w2
        s = 2.0 / (1.0 + 0.25 * (w0 * w0 + w1 * w1 + w2 * w2))
        C = np.array(((0.0, -c2, c1), (c2, 0.0, -c0), (-c1, c0, 0.0)))
        R = _mm3(I3 + s * (C + _mm3(C, C)), Rl)
        t = np.empty(3)
        for a in range(3):
            tl = T_last[j, a, 3]
            t[a] = (tl - T_prev[j, a, 3]) * scale[j] + tl
        z = np.inf
        for i in range(n):
            for a in range(3):
                X[i, a] = (
                    box_model[j, i, 0] * R[a, 0]
                    + box_model[j, i, 1] * R[a, 1]
                    + box_model[j, i, 2] * R[a, 2]
                    + t[a]
                )
            z = min(z, X[i, 2])
        if not z > 0.05:
            ok = False
        _project(X, I3, z0, Kl, dl, pred[:, j], 0)
        _project(X, Rr, tr, Kr, dr, pred[:, j], 1)
        margin[j] = motion[j] * max(age[j], 0.0) / z + blob_px
    wins = np.empty((2 * J, 4), np.int64)
    counts = np.zeros(2, np.int64)
    for s in range(2):
        r = wins[s * J : (s + 1) * J]
        m = 0
        for j in range(J):
            lo0 = lo1 = np.inf
            hi0 = hi1 = -np.inf
            for i in range(n):
                lo0 = min(lo0, pred[s, j, i, 0])
                lo1 = min(lo1, pred[s, j, i, 1])
                hi0 = max(hi0, pred[s, j, i, 0])
                hi1 = max(hi1, pred[s, j, i, 1])
            b0, b1, b2, b3 = lo0 - margin[j], lo1 - margin[j], hi0 + margin[j], hi1 + margin[j]
            if not (np.isfinite(b0) and np.isfinite(b1) and np.isfinite(b2) and np.isfinite(b3)):
                continue
            x0 = min(max(np.int64(np.floor(b0)), 0), W)
            y0 = min(max(np.int64(np.floor(b1)), 0), H)
            x1 = min(max(np.int64(np.ceil(b2)) + 1, 0), W)
            y1 = min(max(np.int64(np.ceil(b3)) + 1, 0), H)
            if x1 > x0 and y1 > y0:
                r[m, 0], r[m, 1], r[m, 2], r[m, 3] = x0, y0, x1, y1
                m += 1
        counts[s] = _merge(r, m, sep)
    return ok, pred, margin, wins, counts


@jit
def _undistort(px, K, d, RR, iters, axis, out, row):
    """``cv2.undistortPoints`` (fixed ``iters``, 5 coefficients, its arithmetic) of one
    pixel ``px`` with the rectification ``RR = P[:3, :3] R``, into ``out[row]`` (the
    disparity axis first)."""
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    ifx = 1.0 / fx
    ify = 1.0 / fy
    u, v = px[0], px[1]
    x = (u - cx) * ifx
    y = (v - cy) * ify
    x0, y0 = x, y
    for _ in range(iters):
        r2 = x * x + y * y
        icdist = 1.0 / (1 + ((d[4] * r2 + d[1]) * r2 + d[0]) * r2)
        if icdist < 0:
            x = (u - cx) * ifx
            y = (v - cy) * ify
            break
        dx = 2 * d[2] * x * y + d[3] * (r2 + 2 * x * x)
        dy = d[2] * (r2 + 2 * y * y) + 2 * d[3] * x * y
        x = (x0 - dx) * icdist
        y = (y0 - dy) * icdist
    xx = RR[0, 0] * x + RR[0, 1] * y + RR[0, 2]
    yy = RR[1, 0] * x + RR[1, 1] * y + RR[1, 2]
    ww = 1.0 / (RR[2, 0] * x + RR[2, 1] * y + RR[2, 2])
    out[row, axis] = xx * ww
    out[row, 1 - axis] = yy * ww


@jit
def pair_points_kernel(lr, left, right, Kl, dl, RRl, il, Kr, dr, RRr, ir, axis, tol,
                       d_lo, d_hi, fb, G):  # fmt: skip
    """The pairs and points of :meth:`WindowedTracking.track` (step 4's end): the LED
    rows with a spot in both images (``lr`` (2, L) from :func:`associate_kernel`),
    rectified (:class:`~navigation.tracking.window_match.StereoPairs`), kept within the
    epipolar tolerance and the depth range, triangulated
    (:func:`navigation.vision.stereo.points_from_rectified`): ``(rows, a, b, P, err,
    n_both)``, ``n_both`` the rows paired before the tests."""
    L = lr.shape[1]
    n_both = 0
    for li in range(L):
        if lr[0, li] >= 0 and lr[1, li] >= 0:
            n_both += 1
    rl = np.empty((n_both, 2))
    rr = np.empty((n_both, 2))
    rows = np.empty(n_both, np.int64)
    k = 0
    for li in range(L):
        if lr[0, li] >= 0 and lr[1, li] >= 0:
            _undistort(left[lr[0, li]], Kl, dl, RRl, il, axis, rl, k)
            _undistort(right[lr[1, li]], Kr, dr, RRr, ir, axis, rr, k)
            rows[k] = li
            k += 1
    keep = np.empty(n_both, np.bool_)
    m = 0
    for k in range(n_both):
        disp = rl[k, 0] - rr[k, 0]
        keep[k] = abs(rl[k, 1] - rr[k, 1]) <= tol and disp >= d_lo and disp <= d_hi
        m += keep[k]
    out_rows = np.empty(m, np.int64)
    a = np.empty(m, np.int64)
    b = np.empty(m, np.int64)
    P = np.empty((m, 3))
    err = np.empty(m)
    q = 0
    for k in range(n_both):
        if not keep[k]:
            continue
        li = rows[k]
        Z = fb / (rl[k, 0] - rr[k, 0])
        h0 = rl[k, 0]
        h1 = (rl[k, 1] + rr[k, 1]) * 0.5
        for c in range(3):
            P[q, c] = (G[c, 0] * h0 + G[c, 1] * h1 + G[c, 2]) * Z
        err[q] = abs(rl[k, 1] - rr[k, 1]) * 0.5
        out_rows[q] = li
        a[q] = lr[0, li]
        b[q] = lr[1, li]
        q += 1
    return out_rows, a, b, P, err, n_both


@register_warm_up
def _warm() -> None:
    rng = np.random.default_rng(0)
    model = rng.normal(size=(2, 4, 3)) * 0.02
    used = np.ones((2, 4), bool)
    T = np.tile(np.eye(4), (2, 1, 1))
    from navigation.vision.camera import bumblebee2

    rig = bumblebee2()
    K, d = rig.left.K.copy(), np.asarray(rig.left.dist, float).copy()
    Tl = T.copy()
    Tl[:, 2, 3] = 0.5
    p = predict_windows_kernel(
        Tl, Tl, np.zeros(2), np.zeros(2), model, np.ones(2), 8.0, K, d, np.eye(3),
        np.zeros(3), K, d, 640, 480, 3,
    )[1]  # fmt: skip
    lr = np.zeros((2, 8), np.int64)
    pair_points_kernel(
        lr, p[0, 0], p[1, 0], K, d, np.eye(3), 5, K, d, np.eye(3), 5, 0, 1.5, 0.0, 1e9, 97.0,
        np.eye(3),
    )  # fmt: skip
    pred = rng.normal(size=(2, 2, 4, 2))
    associate_kernel(
        pred, used.reshape(-1), np.ones(8), rng.normal(size=(3, 2)), rng.normal(size=(2, 2)),
        8.0, 3.0,
    )  # fmt: skip


__all__ = ["associate_kernel", "pair_points_kernel", "predict_windows_kernel"]
