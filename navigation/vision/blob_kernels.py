"""The compiled spot kernels (numba; the switch: :mod:`navigation.vision.kernels`).

:func:`window_blobs` is :func:`navigation.vision.windows.detect_in_windows`, window by
window: threshold into a binary plane with a dark margin (the windows are more than the
morphology's reach apart, so each lies in its own dark plane — the numpy path's
side-by-side canvas, without the canvas), the morphology as separable max / min on the
rows within its reach of a bright one, 8-connected labelling of the plane's runs, and the
per-component sums over the bright pixels.  :func:`component_sums_kernel` is
:func:`navigation.vision.blob_sums.component_sums` (the full frame's threshold and
labelling stay with ``cv2``).  Both sum every component's pixels in the numpy path's
order with its formulas: the same centroids, fluxes and elongations to the last bit; only
the order of the windows' blobs differs (it is unspecified).
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from navigation.vision.kernels import jit, register_warm_up


@jit
def _sums(lab, n_lab, xf, yf, vals, bg, min_area, max_area, max_elong, min_peak):
    """The arithmetic of :func:`navigation.vision.blob_sums.component_sums`, in its order."""
    area = np.zeros(n_lab, np.int64)
    sw = np.zeros(n_lab)
    sx = np.zeros(n_lab)
    sy = np.zeros(n_lab)
    sxx = np.zeros(n_lab)
    syy = np.zeros(n_lab)
    sxy = np.zeros(n_lab)
    peak = np.zeros(n_lab, np.uint8)
    for i in range(lab.shape[0]):
        k = lab[i]
        v = vals[i]
        w = np.float64(v) - bg
        x = xf[i]
        y = yf[i]
        wx = w * x
        wy = w * y
        area[k] += 1
        sw[k] += w
        sx[k] += wx
        sy[k] += wy
        sxx[k] += wx * x
        syy[k] += wy * y
        sxy[k] += wx * y
        if v > peak[k]:
            peak[k] = v
    area[0] = 0
    sw[0] = 1.0
    mx = np.empty(n_lab)
    my = np.empty(n_lab)
    elong = np.empty(n_lab)
    ok = np.empty(n_lab, np.bool_)
    for k in range(n_lab):
        inv = 1.0 / sw[k]
        ax = sx[k] * inv
        ay = sy[k] * inv
        cxx = sxx[k] * inv - ax * ax
        cyy = syy[k] * inv - ay * ay
        cxy = sxy[k] * inv - ax * ay
        half_tr = (cxx + cyy) * 0.5 + 1.0 / 12.0
        d = (cxx - cyy) * 0.5
        disc = np.sqrt(d * d + cxy * cxy)
        e = np.sqrt((half_tr + disc) / max(half_tr - disc, 1e-12))
        mx[k] = ax
        my[k] = ay
        elong[k] = e
        ok[k] = (
            area[k] >= min_area and area[k] <= max_area and e <= max_elong and peak[k] >= min_peak
        )
    ok[0] = False
    return mx, my, area, sw, elong, peak, ok


component_sums_kernel = _sums


@jit(inline=True)
def _next_set(buf, buf64, x, end):
    """The first index ``≥ x`` (below ``end``) where ``buf`` is non-zero, else ``end``;
    zero stretches are skipped 8 bytes at a time through ``buf64`` (its uint64 view)."""
    seven = np.uint64(7)
    eight = np.uint64(8)
    while x < end:
        if (x & seven) == 0 and x + eight <= end:
            if buf64[x >> np.uint64(3)] == 0:
                x += eight
                continue
        if buf[x] != 0:
            return x
        x += np.uint64(1)
    return end


@jit(inline=True)
def _bright_row(fl, base, w, thr, x0, y, xs, ys, vals, n, buf, buf64, rb):
    """Threshold the ``w`` pixels of the flat image ``fl`` from ``base`` into ``buf`` from
    ``rb`` (1: above ``thr``), and append them (image columns from ``x0``, row ``y``) to
    ``xs``, ``ys``, ``vals``; uint64 indices (no wrap-around test: the loops vectorise)."""
    for k in range(w):
        buf[rb + k] = fl[base + k] > thr
    end = rb + w
    x = _next_set(buf, buf64, rb, end)
    while x < end:
        k = x - rb
        xs[n] = x0 + np.int64(k)
        ys[n] = y
        vals[n] = fl[base + k]
        n += 1
        x = _next_set(buf, buf64, x + np.uint64(1), end)
    return n


@jit(inline=True)
def _combine(D, d, S, s, n, dilate):
    """``D[d:d+n] = max(D[d:d+n], S[s:s+n])`` (``min`` for an erosion): uint64 offsets, a
    loop that vectorises."""
    if dilate:
        for x in range(n):
            D[d + x] = max(D[d + x], S[s + x])
    else:
        for x in range(n):
            D[d + x] = min(D[d + x], S[s + x])


@jit
def _morph(S, T, D, bw, ya, yb, r, dilate):
    """One dilation / erosion (square ``2r + 1``, dark outside) of the plane ``S`` (rows
    ``bw`` wide) into ``D`` on its rows ``[ya, yb)`` (the rows outside taken as dark),
    separably through ``T``; every column within ``r`` of the plane's edge is dark."""
    ub = np.uint64(bw)
    lo = np.uint64(r)
    inner = np.uint64(bw - 2 * r)
    k2 = np.uint64(2 * r + 1)
    for y in range(ya - r, yb + r):
        row = np.uint64(y) * ub
        if y < ya or y >= yb:
            for x in range(ub):
                T[row + x] = 0
            continue
        for x in range(lo):
            T[row + x] = 0
            T[row + lo + inner + x] = 0
        for x in range(inner):
            T[row + lo + x] = S[row + x]
        for k in range(np.uint64(1), k2):
            _combine(T, row + lo, S, row + k, inner, dilate)
    for y in range(ya, yb):
        row = np.uint64(y) * ub
        for x in range(lo):
            D[row + x] = 0
            D[row + lo + inner + x] = 0
        top = row - lo * ub
        for x in range(inner):
            D[row + lo + x] = T[top + lo + x]
        for k in range(np.uint64(1), k2):
            _combine(D, row + lo, T, top + k * ub + lo, inner, dilate)


@jit(inline=True)
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@jit
def _window(img, x0, y0, x1, y1, M, thr, ops, r, conn8, zone, buf, buf64, stride):
    """The bright pixels of one window and their component labels (1.., in the raster
    order of their first bright pixel; 0: removed by an opening).  Returns
    ``(xs, ys, vals, labels, n_labels, bad)``, ``bad`` the labels with a pixel outside
    the accepted ``zone`` = (lx, span_x, ly, span_y) (window coordinates, the numpy
    path's unsigned test).  The window lies in a dark plane ``M`` pixels wider on every
    side (``M`` > the morphology's reach); ``buf`` (uint8, ``buf64`` its uint64 view)
    holds four such planes ``stride`` (a multiple of 8) apart, the first zero (and left
    so)."""
    w = x1 - x0
    h = y1 - y0
    bw = w + 2 * M
    bh = h + 2 * M
    size = bw * bh
    A = buf[:size]
    T = buf[stride : stride + size]
    P = (buf[2 * stride : 2 * stride + size], buf[3 * stride : 3 * stride + size])
    cap = 1024
    xs = np.empty(cap, np.int64)
    ys = np.empty(cap, np.int64)
    vals = np.empty(cap, np.uint8)
    n = 0
    t8 = np.uint8(thr)
    fl = img.ravel()
    W = np.uint64(img.shape[1])
    wu = np.uint64(w)
    ylo = bh
    yhi = -1
    for y in range(y0, y1):
        base = np.uint64(y) * W + np.uint64(x0)
        m = np.uint8(0)
        for k in range(wu):
            m = max(m, fl[base + k])
        if m <= t8:  # most rows are dark
            continue
        if n + w > cap:
            cap = 2 * (n + w)
            xs = np.concatenate((xs[:n], np.empty(cap - n, np.int64)))
            ys = np.concatenate((ys[:n], np.empty(cap - n, np.int64)))
            vals = np.concatenate((vals[:n], np.empty(cap - n, np.uint8)))
        yb_ = y - y0 + M
        rb = np.uint64(yb_ * bw + M)
        n = _bright_row(fl, base, wu, t8, x0, y, xs, ys, vals, n, buf, buf64, rb)
        ylo = min(ylo, yb_)
        yhi = max(yhi, yb_)
    if n == 0:
        return xs[:0], ys[:0], vals[:0], np.zeros(0, np.int64), 1, np.zeros(1, np.bool_)
    # the morphology on the rows within its reach of a bright one
    reach = r * ops.shape[0]
    ya = max(ylo - reach, r)
    yb = min(yhi + 1 + reach, bh - r)
    F = A
    off = np.uint64(0)  # the final plane's offset in buf
    for k in range(ops.shape[0]):
        D = P[k % 2]
        _morph(F, T, D, bw, ya, yb, r, ops[k] == 1)
        F = D
        off = np.uint64((2 + k % 2) * stride)
    if ops.shape[0] == 0:
        ya, yb = ylo, yhi + 1
    # runs of the final plane, row by row, and their 8- (4-) connected union
    ub = np.uint64(bw)
    rcap = 256
    run_y = np.empty(rcap, np.int64)
    run_a = np.empty(rcap, np.int64)
    run_b = np.empty(rcap, np.int64)
    nr = 0
    e = 1 if conn8 else 0
    parent = np.empty(rcap, np.int64)
    p0 = p1 = 0  # the previous row's runs
    for y in range(ya, yb):
        row = off + np.uint64(y) * ub
        end = row + ub
        c0 = nr
        x = _next_set(buf, buf64, row, end)
        while x < end:
            start = x
            while x < end and buf[x] != 0:
                x += np.uint64(1)
            if nr == rcap:
                rcap *= 2
                run_y = np.concatenate((run_y, np.empty(rcap - nr, np.int64)))
                run_a = np.concatenate((run_a, np.empty(rcap - nr, np.int64)))
                run_b = np.concatenate((run_b, np.empty(rcap - nr, np.int64)))
                parent = np.concatenate((parent, np.empty(rcap - nr, np.int64)))
            run_y[nr] = y
            run_a[nr] = np.int64(start - row)
            run_b[nr] = np.int64(x - row)
            parent[nr] = nr
            for i in range(p0, p1):  # the previous row's runs touching this one
                if run_b[i] + e <= run_a[nr]:
                    continue
                if run_a[i] >= run_b[nr] + e:
                    break
                ra = _find(parent, i)
                rc = _find(parent, nr)
                if ra != rc:
                    if ra < rc:
                        parent[rc] = ra
                    else:
                        parent[ra] = rc
            nr += 1
            x = _next_set(buf, buf64, x, end)
        if nr > c0:
            p0, p1 = c0, nr
        else:
            p0 = p1 = nr
    # each bright pixel's run (both in raster order), its label
    labels = np.zeros(n, np.int64)
    root_label = np.zeros(nr, np.int64)
    n_lab = 1
    lx, sx, ly, sy = zone
    bad = np.zeros(n + 1, np.bool_)
    q = 0
    for i in range(n):
        by = ys[i] - y0 + M
        bx = xs[i] - x0 + M
        while q < nr and (run_y[q] < by or (run_y[q] == by and run_b[q] <= bx)):
            q += 1
        if q < nr and run_y[q] == by and run_a[q] <= bx:
            root = _find(parent, q)
            lab = root_label[root]
            if lab == 0:
                lab = root_label[root] = n_lab
                n_lab += 1
            labels[i] = lab
            out_x = np.uint64(xs[i] - x0 - lx) > np.uint64(sx)
            if out_x or np.uint64(ys[i] - y0 - ly) > np.uint64(sy):
                bad[lab] = True
    for y in range(ylo, yhi + 1):  # the input plane back to dark
        row = np.uint64(y) * ub
        for x in range(ub):
            A[row + x] = 0
    return xs[:n], ys[:n], vals[:n], labels, n_lab, bad[:n_lab]


@jit
def _windows(left, right, rects, n_left, thr, bg, M, ops, r, conn8, trim,
             min_area, max_area, max_elong, min_peak, buf, stride):  # fmt: skip
    buf64 = buf.view(np.uint64)
    n_out = 0
    cap = 64
    cen = np.empty((cap, 2))
    area = np.empty(cap, np.int64)
    peak = np.empty(cap, np.uint8)
    flux = np.empty(cap)
    elong = np.empty(cap)
    n_first = 0
    for wi in range(rects.shape[0]):
        img = left if wi < n_left else right
        if wi == n_left:
            n_first = n_out
        H, W = img.shape
        x0, y0, x1, y1 = rects[wi, 0], rects[wi, 1], rects[wi, 2], rects[wi, 3]
        w = x1 - x0
        h = y1 - y0
        lx = M if x0 > 0 else trim
        ly = M if y0 > 0 else trim
        hx = M if x1 < W else trim
        hy = M if y1 < H else trim
        zone = (lx, w - 1 - hx - lx, ly, h - 1 - hy - ly)
        xs, ys, vals, lab, n_lab, bad = _window(
            img, x0, y0, x1, y1, M, thr, ops, r, conn8, zone, buf, buf64, stride
        )
        if n_lab <= 1:
            continue
        mx, my, ar, sw, el, pk, ok = _sums(
            lab, n_lab, xs.astype(np.float64), ys.astype(np.float64), vals, bg,
            min_area, max_area, max_elong, min_peak,
        )  # fmt: skip
        for k in range(1, n_lab):
            if not ok[k] or bad[k]:
                continue
            if n_out == cap:
                cap *= 2
                cen = np.concatenate((cen, np.empty((cap - n_out, 2))))
                area = np.concatenate((area, np.empty(cap - n_out, np.int64)))
                peak = np.concatenate((peak, np.empty(cap - n_out, np.uint8)))
                flux = np.concatenate((flux, np.empty(cap - n_out)))
                elong = np.concatenate((elong, np.empty(cap - n_out)))
            cen[n_out, 0] = mx[k]
            cen[n_out, 1] = my[k]
            area[n_out] = ar[k]
            peak[n_out] = pk[k]
            flux[n_out] = sw[k]
            elong[n_out] = el[k]
            n_out += 1
    if n_left >= rects.shape[0]:
        n_first = n_out
    return cen[:n_out], area[:n_out], peak[:n_out], flux[:n_out], elong[:n_out], n_first


#: The morphology as a sequence of operations (1: dilation, 0: erosion).
_OPS = {
    "none": np.zeros(0, np.int64),
    "close": np.array([1, 0], np.int64),
    "open": np.array([0, 1], np.int64),
    "open-close": np.array([0, 1, 1, 0], np.int64),
}


def window_blobs(
    left: np.ndarray, right: np.ndarray, rects: np.ndarray, n_left: int, cfg: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """The spots of :func:`navigation.vision.windows.detect_in_windows` in the windows
    ``rects`` (n, 4) int64 ``[x0, y0, x1, y1)`` [px], the first ``n_left`` in ``left``, the
    rest in ``right`` (apart and inside their images), ``cfg`` a
    :class:`~navigation.vision.blob_config.BlobConfig`: ``(centroids (K, 2) [px], areas,
    peaks, fluxes, elongations, K_left)`` — the left image's spots first."""
    ops = _OPS[cfg.morphology] if cfg.kernel > 1 else _OPS["none"]
    bg = float(cfg.threshold if cfg.background is None else cfg.background)
    M = cfg.reach + 1
    size = max((y1 - y0 + 2 * M) * (x1 - x0 + 2 * M) for x0, y0, x1, y1 in rects.tolist())
    size = -(-size // 8) * 8  # planes 8-byte aligned (the word skips)
    buf = _scratch(4 * size)
    return _windows(
        left, right, rects, n_left, cfg.threshold, bg, M, ops, cfg.kernel // 2,
        cfg.connectivity == 8, 1 if cfg.reject_border else 0, cfg.min_area, cfg.max_area,
        float(cfg.max_elongation), cfg.min_peak, buf, size,
    )  # fmt: skip


def _scratch(size: int) -> np.ndarray:
    """The thread's zeroed plane scratch of at least ``size`` bytes (the kernels leave
    its first plane zero; a fresh buffer per call would pay its page faults)."""
    got = getattr(_SCRATCH, "buf", None)
    if got is None or got.size < size:
        got = _SCRATCH.buf = np.zeros(-(-max(size, 1 << 18) // 8) * 8, np.uint8)
    return got


_SCRATCH = threading.local()


@register_warm_up
def _warm_blobs() -> None:
    from navigation.vision.blob_config import BlobConfig

    img = np.zeros((32, 32), np.uint8)
    img[10:13, 10:13] = 200
    window_blobs(img, img, np.array([[0, 0, 32, 32], [2, 2, 30, 30]], np.int64), 1, BlobConfig())
    lab = np.array([0, 1, 1], np.intp)
    v = np.array([40, 50, 60], np.uint8)
    x = np.array([1.0, 2.0, 3.0])
    component_sums_kernel(lab, 2, x, x, v, 30.0, 3, 2500, 3.0, 50)


__all__ = ["component_sums_kernel", "window_blobs"]
