"""Compiled kernels of the tracking mode's fits, gates and refit
(:mod:`navigation.tracking.windowed`, step 5; the switch: :mod:`navigation.vision.kernels`):
:func:`fit_kernel` and :func:`gates_kernel` of :func:`navigation.tracking.window_fit.fit`
/ :func:`~navigation.tracking.window_fit.gates`, :func:`gauss_newton_kernel` of
:func:`navigation.tracking.pose_refine.gauss_newton`, for every tracked marker in one
call each.  The 3 × 3 SVD and the 6 × 6 solves are LAPACK's / a pivoted LU instead of
numpy's LAPACK calls: rotations and poses agree to rounding (≈ 1e-15; the tests assert
1e-9 m).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from navigation.tracking.pose_refine import MAX_STEP
from navigation.vision.kernels import jit, register_warm_up


@jit(inline=True)
def _mm3(A, B):
    """``A @ B`` of 3 × 3 matrices (loops: a BLAS call costs more than the product)."""
    C = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
    return C


@jit
def fit_kernel(model, meas, used):
    """:func:`navigation.tracking.window_fit.fit`: ``(R, t, residuals, rms, sv, centroid)``."""
    J, n = used.shape
    R_out = np.empty((J, 3, 3))
    t_out = np.empty((J, 3))
    res = np.zeros((J, n, 3))
    rms = np.empty(J)
    sv_out = np.empty((J, 3))
    cp_out = np.empty((J, 3))
    for j in range(J):
        wsum = 0.0
        cm = np.zeros(3)
        cp = np.zeros(3)
        for i in range(n):
            if used[j, i]:
                wsum += 1.0
                for a in range(3):
                    cm[a] += model[j, i, a]
                    cp[a] += meas[j, i, a]
        wsum = max(wsum, 1e-300)
        cm /= wsum
        cp /= wsum
        H = np.zeros((3, 3))
        for i in range(n):
            if used[j, i]:
                for a in range(3):
                    q = model[j, i, a] - cm[a]
                    for b in range(3):
                        H[a, b] += q * meas[j, i, b]
        U, sv, Vt = np.linalg.svd(H)
        V = Vt.T.copy()
        R = _mm3(V, U.T)
        det = (
            R[0, 0] * (R[1, 1] * R[2, 2] - R[1, 2] * R[2, 1])
            - R[0, 1] * (R[1, 0] * R[2, 2] - R[1, 2] * R[2, 0])
            + R[0, 2] * (R[1, 0] * R[2, 1] - R[1, 1] * R[2, 0])
        )
        if det < 0:  # a reflection: flip the axis of the smallest singular value
            V[:, 2] = -V[:, 2]
            R = _mm3(V, U.T)
        t = np.empty(3)
        for a in range(3):
            t[a] = cp[a] - (R[a, 0] * cm[0] + R[a, 1] * cm[1] + R[a, 2] * cm[2])
        r2 = 0.0
        for i in range(n):
            if used[j, i]:
                for a in range(3):
                    e = meas[j, i, a] - (
                        R[a, 0] * model[j, i, 0] + R[a, 1] * model[j, i, 1] + R[a, 2] * model[j, i, 2]
                    ) - t[a]  # fmt: skip
                    res[j, i, a] = e
                    r2 += e * e
        R_out[j] = R
        t_out[j] = t
        rms[j] = np.sqrt(r2 / wsum)
        sv_out[j] = sv
        cp_out[j] = cp
    return R_out, t_out, res, rms, sv_out, cp_out


@jit
def gates_kernel(lims, reject_fragile, fragile, bits, normals, has_normal, any_normal,
                 s2, rig_center, R, t, res, rms, sv, cp, meas, used, count, T_last, age):  # fmt: skip
    """:func:`navigation.tracking.window_fit.gates`; ``lims`` = (prior_translation_m,
    prior_speed_m_s, prior_rotation_rad, prior_angular_speed_rad_s, max_nrms, max_chi_3,
    max_chi, rms_abs_max_m, collinear_ratio, min_facing_cos)."""
    J, n = used.shape
    ok = np.empty(J, np.bool_)
    chi2 = np.zeros((J, n))
    a2, b2, c2 = s2
    for j in range(J):
        d2 = 0.0
        cos = 0.0
        for a in range(3):
            d = t[j, a] - T_last[j, a, 3]
            d2 += d * d
            for b in range(3):
                cos += T_last[j, a, b] * R[j, a, b]
        cos = (cos - 1.0) * 0.5
        good = d2 <= (lims[0] + lims[1] * age[j]) ** 2
        ang = min(lims[2] + lims[3] * age[j], np.pi)
        good &= cos >= np.cos(ang)
        tot = 0.0
        top = 0.0
        mask = 0
        for i in range(n):
            z2 = 0.0
            for a in range(3):
                z = meas[j, i, a] - rig_center[a]
                z2 += z * z
            r2 = 0.0
            for a in range(3):
                r2 += res[j, i, a] * res[j, i, a]
            c = r2 * used[j, i] / ((z2 * a2 + b2) * z2 + c2)
            chi2[j, i] = c
            tot += c
            top = max(top, c)
            if used[j, i]:
                mask += bits[i]
        good &= tot <= lims[4] ** 2 * count[j]
        good &= top <= (lims[5] ** 2 if count[j] <= 3 else lims[6] ** 2)
        good &= rms[j] <= lims[7]
        good &= sv[j, 1] > lims[8] * sv[j, 0]
        if reject_fragile:
            good &= not fragile[j, mask]
        if any_normal and has_normal[j]:
            facing = 0.0
            c2n = 0.0
            for a in range(3):
                nc = (
                    R[j, a, 0] * normals[j, 0]
                    + R[j, a, 1] * normals[j, 1]
                    + R[j, a, 2] * normals[j, 2]
                )
                facing -= nc * cp[j, a]
                c2n += cp[j, a] * cp[j, a]
            good &= facing > lims[9] * np.sqrt(c2n)
        ok[j] = good
    return ok, chi2


@jit
def _solve6(H, g):
    """``H⁻¹ g`` by LU with partial pivoting (NaN for a singular ``H``)."""
    A = H.copy()
    x = g.copy()
    m = A.shape[0]
    for c in range(m):
        p = c
        for r in range(c + 1, m):
            if abs(A[r, c]) > abs(A[p, c]):
                p = r
        if A[p, c] == 0.0:
            x[:] = np.nan
            return x
        if p != c:
            for k in range(m):
                A[c, k], A[p, k] = A[p, k], A[c, k]
            x[c], x[p] = x[p], x[c]
        for r in range(c + 1, m):
            f = A[r, c] / A[c, c]
            for k in range(c, m):
                A[r, k] -= f * A[c, k]
            x[r] -= f * x[c]
    for c in range(m - 1, -1, -1):
        s = x[c]
        for k in range(c + 1, m):
            s -= A[c, k] * x[k]
        x[c] = s / A[c, c]
    return x


@jit
def gauss_newton_kernel(T0, model, meas, W, iterations, max_step):
    """:func:`navigation.tracking.pose_refine.gauss_newton` (without its ``J`` buffer):
    the refined poses (M, 4, 4) and the residuals (M, n, 3) at them."""
    M, n = model.shape[:2]
    out = T0.copy()
    res = np.empty((M, n, 3))
    Jm = np.zeros((3, 6))
    WJ = np.empty((3, 6))
    for m in range(M):
        R = T0[m, :3, :3].copy()
        t = T0[m, :3, 3].copy()
        ok = True
        for _ in range(iterations):
            H = np.zeros((6, 6))
            g = np.zeros(6)
            for i in range(n):
                q0 = R[0, 0] * model[m, i, 0] + R[0, 1] * model[m, i, 1] + R[0, 2] * model[m, i, 2]
                q1 = R[1, 0] * model[m, i, 0] + R[1, 1] * model[m, i, 1] + R[1, 2] * model[m, i, 2]
                q2 = R[2, 0] * model[m, i, 0] + R[2, 1] * model[m, i, 1] + R[2, 2] * model[m, i, 2]
                # J = [−[q]× | I]
                Jm[0, 1], Jm[0, 2] = q2, -q1
                Jm[1, 0], Jm[1, 2] = -q2, q0
                Jm[2, 0], Jm[2, 1] = q1, -q0
                Jm[0, 3] = Jm[1, 4] = Jm[2, 5] = 1.0
                r0 = meas[m, i, 0] - q0 - t[0]
                r1 = meas[m, i, 1] - q1 - t[1]
                r2 = meas[m, i, 2] - q2 - t[2]
                for a in range(3):
                    for c in range(6):
                        WJ[a, c] = (
                            W[m, i, a, 0] * Jm[0, c]
                            + W[m, i, a, 1] * Jm[1, c]
                            + W[m, i, a, 2] * Jm[2, c]
                        )
                for c in range(6):
                    g[c] += WJ[0, c] * r0 + WJ[1, c] * r1 + WJ[2, c] * r2
                    for d in range(6):
                        H[c, d] += WJ[0, c] * Jm[0, d] + WJ[1, c] * Jm[1, d] + WJ[2, c] * Jm[2, d]
            delta = _solve6(H, g)
            for c in range(6):
                if not abs(delta[c]) <= max_step[c]:  # NaN too
                    ok = False
            if not ok:
                break
            # R ← cay(δω) R, t ← t + δt
            w0, w1, w2 = 0.5 * delta[0], 0.5 * delta[1], 0.5 * delta[2]
            s = 2.0 / (
                1.0 + 0.25 * (delta[0] * delta[0] + delta[1] * delta[1] + delta[2] * delta[2])
            )
            C = np.array(((0.0, -w2, w1), (w2, 0.0, -w0), (-w1, w0, 0.0)))
            Q = np.eye(3) + s * (C + _mm3(C, C))
            R = _mm3(Q, R)
            for a in range(3):
                t[a] += delta[3 + a]
        if not ok:  # keeps its start pose
            R = T0[m, :3, :3].copy()
            t = T0[m, :3, 3].copy()
        out[m, :3, :3] = R
        out[m, :3, 3] = t
        for i in range(n):
            for a in range(3):
                res[m, i, a] = meas[m, i, a] - (
                    R[a, 0] * model[m, i, 0] + R[a, 1] * model[m, i, 1] + R[a, 2] * model[m, i, 2]
                ) - t[a]  # fmt: skip
    return out, res


@jit
def ray_weights_kernel(meas, used, mid, ka, kb, tol2):
    """:meth:`navigation.tracking.pose_refine.RayNoise.weights` of the points ``meas``
    (J, n, 3) times ``used`` (J, n) (its arithmetic; ``mid``, ``ka``, ``kb``, ``tol2`` its
    constants): the information matrices (J, n, 3, 3) [1/m²], zero on the LEDs not used."""
    J, n = used.shape
    W = np.zeros((J, n, 3, 3))
    d = np.empty(3)
    for j in range(J):
        for i in range(n):
            if not used[j, i]:
                continue
            z = max(meas[j, i, 2], 1e-3)
            Z2 = z * z
            a = ka / Z2
            b = kb / (Z2 * Z2)
            if tol2 > 0.0:
                a = 1.0 / (1.0 / a + tol2)
                b = 1.0 / (1.0 / b + tol2)
            dd = 0.0
            for k in range(3):
                d[k] = meas[j, i, k] - mid[k]
                dd += d[k] * d[k]
            c = (b - a) / dd
            for k in range(3):
                for m in range(3):
                    W[j, i, k, m] = (c * d[k]) * d[m]
                W[j, i, k, k] += a
    return W


@jit
def refit_kernel(R, t, model, meas, used, mid, ka, kb, tol2, iterations, max_step):
    """The windowed path's refit in one call: the poses (J, 4, 4) of the SVD fits ``R``
    (J, 3, 3), ``t`` (J, 3), :func:`ray_weights_kernel`'s information matrices and
    :func:`gauss_newton_kernel` from them (the same arithmetic as the three steps)."""
    J = R.shape[0]
    T0 = np.zeros((J, 4, 4))
    for j in range(J):
        for a in range(3):
            for b in range(3):
                T0[j, a, b] = R[j, a, b]
            T0[j, a, 3] = t[j, a]
        T0[j, 3, 3] = 1.0
    W = ray_weights_kernel(meas, used, mid, ka, kb, tol2)
    return gauss_newton_kernel(T0, model, meas, W, iterations, max_step)


def refit(noise: Any, R: Any, t: Any, model: Any, meas: Any, used: Any, iterations: int) -> Any:
    """:func:`refit_kernel` with the constants of ``noise`` (a
    :class:`~navigation.tracking.pose_refine.RayNoise`) and
    :data:`~navigation.tracking.pose_refine.MAX_STEP`: ``(poses, residuals)``."""
    return refit_kernel(
        R, t, model, meas, used, noise.mid, noise._ka, noise._kb, float(noise.tolerance2),
        iterations, MAX_STEP,
    )  # fmt: skip


def ray_weights(noise: Any, meas: Any, used: Any) -> Any:
    """:func:`ray_weights_kernel` with the constants of ``noise`` (a
    :class:`~navigation.tracking.pose_refine.RayNoise`; the tests hold the two equal)."""
    return ray_weights_kernel(meas, used, noise.mid, noise._ka, noise._kb, float(noise.tolerance2))


def gauss_newton(T0: Any, model: Any, meas: Any, W: Any, iterations: int) -> tuple[Any, Any]:
    """:func:`gauss_newton_kernel` with :data:`~navigation.tracking.pose_refine.MAX_STEP`."""
    return gauss_newton_kernel(T0, model, meas, W, iterations, MAX_STEP)


@register_warm_up
def _warm() -> None:
    rng = np.random.default_rng(0)
    model = rng.normal(size=(2, 4, 3)) * 0.02
    used = np.ones((2, 4), bool)
    meas = model + np.array([0.0, 0.0, 0.5])
    R, t, res, rms, sv, cp = fit_kernel(model, meas, used)
    T = np.tile(np.eye(4), (2, 1, 1))
    lims = (1.0,) * 10
    gates_kernel(
        lims, True, np.zeros((2, 16), bool), 1 << np.arange(4), np.zeros((2, 3)),
        np.zeros(2, bool), False, (1.0, 1.0, 1.0), np.zeros(3), R, t, res, rms, sv, cp,
        meas, used, used.sum(axis=1), T, np.zeros(2),
    )  # fmt: skip
    W = ray_weights_kernel(meas, used, np.zeros(3), 1.0, 1.0, 0.0)
    gauss_newton(T, model, meas, W, 2)
    refit_kernel(R, t, model, meas, used, np.zeros(3), 1.0, 1.0, 0.0, 2, MAX_STEP)


__all__ = [
    "fit_kernel",
    "gates_kernel",
    "gauss_newton",
    "gauss_newton_kernel",
    "ray_weights",
    "ray_weights_kernel",
    "refit",
    "refit_kernel",
]
