"""Compiled kernels of the tracker's per-pair hot path (numba), and the switch between
them and the numpy path.

The windowed tracker (:mod:`navigation.tracking.windowed`) pays a few hundred small numpy
calls per stereo pair, each a microsecond or two of dispatch: the arithmetic is a few
thousand pixels and a few dozen spots.  With numba installed (the ``speed`` extra) these
kernels do the same work in one call each:

* :func:`window_blobs`: the spot detection inside windows
  (:func:`navigation.vision.windows.detect_in_windows`): threshold, morphology,
  8-connected labelling and the per-component sums, window by window on the bright
  pixels only (the windows are more than the morphology's reach apart, so each lies in
  its own dark plane — the numpy path's side-by-side canvas, without the canvas);
* :func:`component_sums_kernel`: the per-component sums of
  :func:`navigation.vision.blob_sums.component_sums` (the full-frame detector's, whose
  threshold and labelling stay with ``cv2``).

The association and fit kernels of the tracking mode are
:mod:`navigation.tracking.window_kernels` (they use :func:`jit` and :func:`enabled`).

Same numbers.  The kernels sum every component's pixels in the numpy path's order (its
raster order in the window), with the same formulas, so centroids, fluxes and
elongations are the numpy path's to the last bit (the tests assert 1e-9 px); only the
order of the windows' blobs differs (it is unspecified).

Switch.  ``DENTNAV_KERNELS=numpy`` (environment, read at import) forces the numpy path,
``numba`` requires the kernels (an :class:`ImportError` without numba); unset, the
kernels are used when numba imports.  :func:`set_backend` switches at run time (tests
run both paths), :func:`backend` says which is in use, :func:`warm_up` compiles every
kernel (``cache=True``: once per machine, then loaded from ``__pycache__``).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

try:
    import numba

    HAVE_NUMBA = True
except ImportError:  # the numpy path
    numba = None
    HAVE_NUMBA = False

_BACKENDS = ("numpy", "numba")
_WARMERS: list[Callable[[], None]] = []


def _initial() -> str:
    want = os.environ.get("DENTNAV_KERNELS", "").strip().lower()
    if want not in ("", *_BACKENDS):
        raise ValueError(f"DENTNAV_KERNELS={want!r}: expected 'numpy' or 'numba'")
    if want == "numba" and not HAVE_NUMBA:
        raise ImportError(
            "DENTNAV_KERNELS=numba but numba is not installed (pip install dentnav[speed])"
        )
    if want == "numpy":
        return "numpy"
    return "numba" if HAVE_NUMBA else "numpy"


_STATE = {"numba": _initial() == "numba"}


def backend() -> str:
    """``"numba"`` when the compiled kernels are in use, else ``"numpy"``."""
    return "numba" if _STATE["numba"] else "numpy"


def enabled() -> bool:
    """Whether the compiled kernels are in use (read on every call: cheap)."""
    return _STATE["numba"]


def set_backend(name: str) -> str:
    """Use the ``"numba"`` kernels or the ``"numpy"`` path from now on; returns the previous
    backend.  Raises :class:`ImportError` for ``"numba"`` without numba."""
    if name not in _BACKENDS:
        raise ValueError(f"backend {name!r}: expected 'numpy' or 'numba'")
    if name == "numba" and not HAVE_NUMBA:
        raise ImportError("numba is not installed (pip install dentnav[speed])")
    before = backend()
    _STATE["numba"] = name == "numba"
    return before


def jit(fn: Callable[..., Any] | None = None, *, inline: bool = False) -> Any:
    """``numba.njit(cache=True, error_model="numpy")`` when numba imports (``inline``: inlined into its callers,
    for the small helpers called per pixel); the plain function otherwise (never called
    then: the callers take the numpy path)."""
    if fn is None:
        return lambda f: jit(f, inline=inline)
    if numba is None:
        return fn
    # error_model="numpy": a division by zero gives inf / NaN as numpy's, not an exception
    return numba.njit(cache=True, error_model="numpy", inline="always" if inline else "never")(fn)


def register_warm_up(fn: Callable[[], None]) -> Callable[[], None]:
    """Register a function that calls kernels once on small inputs (:func:`warm_up`)."""
    _WARMERS.append(fn)
    return fn


def warm_up() -> str:
    """Compile (or load from the cache) every kernel when they are in use, so that no
    timing counts the JIT (the kernels of the modules imported so far: the tracker's
    register theirs on import); returns :func:`backend`."""
    if enabled():
        for fn in _WARMERS:
            fn()
    return backend()


# --- the spot kernels ----------------------------------------------------------------------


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
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@jit(inline=True)
def _bright_row(fl, base, w, thr, x0, y, xs, ys, vals, n):
    """Append the pixels above ``thr`` of the ``w`` pixels of the flat image ``fl`` from
    ``base`` (uint64: no wrap-around test; image columns from ``x0``, row ``y``)."""
    for k in range(w):
        v = fl[base + k]
        if v > thr:
            xs[n] = x0 + np.int64(k)
            ys[n] = y
            vals[n] = v
            n += 1
    return n


@jit
def _morph(mask, cur, n_cur, bw, r, bit_in, bit_out, dilate):
    """One dilation / erosion (square ``2r + 1``, dark outside) of the pixels ``cur[:n_cur]``
    (flat indices into ``mask``, whose ``bit_in`` they hold): sets ``bit_out`` and returns
    the new list.  Dilation writes around the set pixels, erosion keeps those whose whole
    neighbourhood is set."""
    out = np.empty(n_cur * (2 * r + 1) ** 2 if dilate else n_cur, np.int64)
    n = 0
    for i in range(n_cur):
        p = cur[i]
        if dilate:
            for dy in range(-r, r + 1):
                for dx in range(-r, r + 1):
                    q = p + dy * bw + dx
                    if not mask[q] & bit_out:
                        mask[q] |= bit_out
                        out[n] = q
                        n += 1
        else:
            keep = True
            for dy in range(-r, r + 1):
                for dx in range(-r, r + 1):
                    if not mask[p + dy * bw + dx] & bit_in:
                        keep = False
            if keep:
                mask[p] |= bit_out
                out[n] = p
                n += 1
    return out, n


@jit
def _window(img, x0, y0, x1, y1, M, thr, ops, r, conn8, zone, mask, idx):
    """The bright pixels of one window and their component labels (1.., in the raster
    order of their first bright pixel; 0: removed by an opening).  Returns
    ``(xs, ys, vals, labels, n_labels, bad)``, ``bad`` the labels with a pixel outside
    the accepted ``zone`` = (lx, span_x, ly, span_y) (window coordinates, the numpy
    path's unsigned test).  ``mask`` (uint8) and ``idx`` (int32): scratch of at least the
    window's size with a margin ``M``, ``mask`` zero (and left so: a fresh buffer per
    window costs its page faults)."""
    w = x1 - x0
    bw = w + 2 * M
    cap = 1024
    xs = np.empty(cap, np.int64)
    ys = np.empty(cap, np.int64)
    vals = np.empty(cap, np.uint8)
    n = 0
    t8 = np.uint8(thr)
    fl = img.ravel()
    W = np.uint64(img.shape[1])
    wu = np.uint64(w)
    for y in range(y0, y1):
        base = np.uint64(y) * W + np.uint64(x0)
        m = np.uint8(0)
        for k in range(wu):
            v = fl[base + k]
            if v > m:
                m = v
        if m <= t8:  # most rows are dark
            continue
        if n + w > cap:
            cap = 2 * (n + w)
            xs = np.concatenate((xs[:n], np.empty(cap - n, np.int64)))
            ys = np.concatenate((ys[:n], np.empty(cap - n, np.int64)))
            vals = np.concatenate((vals[:n], np.empty(cap - n, np.uint8)))
        n = _bright_row(fl, base, wu, t8, x0, y, xs, ys, vals, n)
    flat = np.empty(n, np.int64)
    for i in range(n):
        flat[i] = (ys[i] - y0 + M) * bw + (xs[i] - x0 + M)
        mask[flat[i]] = 1
    cur = flat
    n_cur = n
    bit = 1
    grown = flat  # every pixel a dilation set (for clearing the mask)
    n_grown = 0
    for k in range(ops.shape[0]):
        cur, n_cur = _morph(mask, cur, n_cur, bw, r, bit, bit << 1, ops[k] == 1)
        if ops[k] == 1:
            grown = np.concatenate((grown, cur[:n_cur]))
            n_grown += n_cur
        bit <<= 1
    # union-find over the final pixels (idx: list position, read only where the bit is set)
    for i in range(n_cur):
        idx[cur[i]] = i
    parent = np.arange(n_cur)
    offs = np.array([1, bw, bw - 1, bw + 1])  # the forward neighbours (8: all four)
    n_off = 4 if conn8 else 2
    for i in range(n_cur):
        p = cur[i]
        for o in range(n_off):
            q = p + offs[o]
            if mask[q] & bit:
                a = _find(parent, i)
                b = _find(parent, idx[q])
                if a != b:
                    if a < b:
                        parent[b] = a
                    else:
                        parent[a] = b
    labels = np.zeros(n, np.int64)
    root_label = np.zeros(n_cur, np.int64)
    n_lab = 1
    lx, sx, ly, sy = zone
    bad = np.zeros(n + 1, np.bool_)
    for i in range(n):
        f = flat[i]
        if mask[f] & bit:
            root = _find(parent, idx[f])
            lab = root_label[root]
            if lab == 0:
                lab = root_label[root] = n_lab
                n_lab += 1
            labels[i] = lab
            out_x = np.uint64(xs[i] - x0 - lx) > np.uint64(sx)
            if out_x or np.uint64(ys[i] - y0 - ly) > np.uint64(sy):
                bad[lab] = True
    for i in range(n + n_grown):
        mask[grown[i]] = 0
    return xs[:n], ys[:n], vals[:n], labels, n_lab, bad[:n_lab]


@jit
def _windows(left, right, rects, n_left, thr, bg, M, ops, r, conn8, trim,
             min_area, max_area, max_elong, min_peak, mask, idx):  # fmt: skip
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
            img, x0, y0, x1, y1, M, thr, ops, r, conn8, zone, mask, idx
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
    mask, idx = _scratch(size)
    return _windows(
        left, right, rects, n_left, cfg.threshold, bg, M, ops, cfg.kernel // 2,
        cfg.connectivity == 8, 1 if cfg.reject_border else 0, cfg.min_area, cfg.max_area,
        float(cfg.max_elongation), cfg.min_peak, mask, idx,
    )  # fmt: skip


def _scratch(size: int) -> tuple[np.ndarray, np.ndarray]:
    """The thread's zeroed mask and index scratch of at least ``size`` pixels."""
    got = getattr(_SCRATCH, "buf", None)
    if got is None or got[0].size < size:
        n = max(size, 1 << 16)
        got = _SCRATCH.buf = (np.zeros(n, np.uint8), np.empty(n, np.int32))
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


__all__ = [
    "HAVE_NUMBA",
    "backend",
    "component_sums_kernel",
    "enabled",
    "jit",
    "register_warm_up",
    "set_backend",
    "warm_up",
    "window_blobs",
]
