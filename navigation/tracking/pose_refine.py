"""Marker pose refinement with the stereo camera's anisotropic noise (weighted rigid fit).

A triangulated LED is known far better across the viewing ray than along it: with centroid
noise ``σ`` [px], focal length ``f`` [px] and baseline ``B`` [m], a point at depth ``Z`` [m]
has (DESIGN.md's depth formula, both images averaged)

    σ_lateral ≈ Z σ / (f √2) ,        σ_ray ≈ √2 Z² σ / (f B)

— at 0.65 m and 0.1 px, 0.06 mm vs 0.5 mm.  The SVD pose of the identification (Arun /
Umeyama) weights every axis alike, so the depth noise leaks into the marker's rotation
(≈ 1–2° per frame for a 5-LED 20 mm marker seen at a slant).  :func:`refine_poses` re-fits
the poses by Gauss–Newton on the Mahalanobis distance

    E(T) = Σ_i (p_i − T m_i)ᵀ W_i (p_i − T m_i),   W_i = (I − r rᵀ)/σ_lat² + r rᵀ/σ_ray²

(``r`` the unit ray from the baseline's midpoint), the maximum-likelihood pose under that
noise model to first order (cf. Matei & Meer 1999, heteroscedastic registration).  A marker
seen at a slant gains the most: its tilt shows up as lateral foreshortening, measured well.
Only the ratio ``σ_ray/σ_lat = 2Z/B`` shapes the optimum; ``σ`` scales ``E`` alone.

The update is a left perturbation ``R ← cay(ω) R``, ``t ← t + δt`` (the Cayley map: a
rotation equal to ``exp(ω)`` to second order, :func:`cayley_batch`) with the point Jacobian
``∂(R m + t)/∂(ω, δt) = [−[R m]×, I]``; the SVD pose is within noise of the optimum, so one
or two steps converge (the residual nonlinearity is second order in the ≈ 0.002–0.02 rad
step).  All markers of a frame are solved in one batch (padded with zero-weight points) in
a fixed number of numpy calls: two steps for three markers add ≈ 15 % to the tracker's
time per frame (``dentnav bench tracking``).

:class:`PoseRefiner` applies it to every stereo-posed :class:`MarkerPose` of a frame (the
tracker's ``refine_poses`` option, :mod:`navigation.tracking.tracker`).  Units: m, px, rad.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence

import numpy as np

from navigation.markers.geometry import MarkerGeometry
from navigation.markers.pose import MarkerPose, MarkerStatus
from navigation.vision.camera import StereoRig
from planning.errors import InputError, ShapeError
from planning.se3 import Array

#: Largest accepted Gauss–Newton step, per component of ``(ω [rad], δt [m])``: a larger
#: one means a degenerate fit (near-collinear LEDs), and the marker keeps its SVD pose.
MAX_STEP = np.array([0.2, 0.2, 0.2, 0.01, 0.01, 0.01])

#: ``q @ _CROSS`` reshaped (…, 3, 3) is ``[q]×``; ``q @ _NEG_CROSS``, ``−[q]×``.
_CROSS = np.zeros((3, 3, 3))
_CROSS[2, 0, 1], _CROSS[1, 0, 2] = -1.0, 1.0
_CROSS[2, 1, 0], _CROSS[0, 1, 2] = 1.0, -1.0
_CROSS[1, 2, 0], _CROSS[0, 2, 1] = -1.0, 1.0
_CROSS = _CROSS.reshape(3, 9)
_NEG_CROSS = -_CROSS
_HALF_CROSS = 0.5 * _CROSS
_EYE = np.eye(3)


class RayNoise:
    """The stereo noise model of the module docstring for ``rig`` and centroid noise
    ``sigma_px`` [px], for a point that averages ``n_points`` triangulated LEDs (e.g. a
    marker's LED centroid: ``σ/√n``).  Called on a point in ``cam`` [m] it returns
    ``(ray, (σ_lateral, σ_ray))`` [m].

    ``tolerance`` [m]: per-axis σ of each LED's position as built against its design.  It
    adds ``tolerance² I`` to every point's covariance in :meth:`weights`: without it the
    fit trusts the lateral components ~(2Z/B)² times more than the depth and tilts a marker
    by tenths of a degree to absorb a few hundredths of a millimetre of manufacturing
    offset, a tilt that changes with the view."""

    def __init__(
        self, rig: StereoRig, sigma_px: float, n_points: int = 1, tolerance: float = 0.0
    ) -> None:
        if not isinstance(rig, StereoRig):
            raise InputError(field="rig", value=type(rig).__name__, expected="a StereoRig")
        if not (math.isfinite(sigma_px) and sigma_px > 0):
            raise InputError(
                field="sigma_px", value=sigma_px, expected="a positive noise level [px]"
            )
        if not (isinstance(n_points, int) and n_points >= 1):
            raise InputError(field="n_points", value=n_points, expected="an integer ≥ 1")
        if not (math.isfinite(tolerance) and 0.0 <= tolerance <= 1e-3):
            raise InputError(field="tolerance", value=tolerance, expected="0–1 mm [m]")
        self.tolerance2 = float(tolerance) ** 2
        self.f = float(rig.left.fx)
        self.B = float(rig.baseline)
        self.mid = 0.5 * np.asarray(rig.right_center, dtype=float)
        self.sigma = float(sigma_px) / math.sqrt(n_points)
        self._ka = 2.0 * (self.f / self.sigma) ** 2  # 1/σ_lat² = ka / Z²
        self._kb = 0.5 * (self.f * self.B / self.sigma) ** 2  # 1/σ_ray² = kb / Z⁴

    def __call__(self, p_cam: Array) -> tuple[Array, tuple[float, float]]:
        d = np.asarray(p_cam, dtype=float) - self.mid
        ray = d / float(np.linalg.norm(d))
        Z = max(float(p_cam[2]), 1e-3)
        s_lat = Z * self.sigma / (self.f * math.sqrt(2.0))
        s_ray = math.sqrt(2.0) * Z * Z * self.sigma / (self.f * self.B)
        return ray, (s_lat, s_ray)

    def weights(self, points: Array) -> Array:
        """Information matrices ``W_i`` (..., 3, 3) [1/m²] of points (..., 3) in ``cam``."""
        p = np.asarray(points, dtype=float)
        d = p - self.mid
        Z2 = np.maximum(p[..., 2], 1e-3) ** 2
        a = self._ka / Z2  # 1/σ_lat²
        b = self._kb / (Z2 * Z2)  # 1/σ_ray²
        if self.tolerance2 > 0.0:
            a = 1.0 / (1.0 / a + self.tolerance2)
            b = 1.0 / (1.0 / b + self.tolerance2)
        c = (b - a) / (d * d).sum(axis=-1)  # (1/σ_ray² − 1/σ_lat²)/|d|²
        dd = (c[..., None] * d)[..., :, None] * d[..., None, :]
        return a[..., None, None] * _EYE + dd


def point_weights(points: Array, rig: StereoRig, sigma_px: float) -> Array:
    """Information matrices ``W_i`` (n, 3, 3) [1/m²] of triangulated points (n, 3) [m]."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ShapeError(field="points", value=f"shape {pts.shape}", expected="(n, 3)")
    return RayNoise(rig, sigma_px).weights(pts)


def _check(T0: Array, model: Array, measured: Array, weights: Array) -> None:
    """Shapes of a batch: (M,4,4), (M,n,3), (M,n,3), (M,n,3,3), finite, n ≥ 3."""
    if T0.ndim != 3 or T0.shape[1:] != (4, 4):
        raise ShapeError(field="T0", value=f"shape {T0.shape}", expected="(4, 4) or (M, 4, 4)")
    M = T0.shape[0]
    if model.ndim != 3 or model.shape[0] != M or model.shape[2] != 3 or model.shape[1] < 3:
        raise ShapeError(
            field="model_points", value=f"shape {model.shape}", expected=f"({M}, n ≥ 3, 3)"
        )
    n = model.shape[1]
    if measured.shape != model.shape:
        raise ShapeError(
            field="measured", value=f"shape {measured.shape}", expected=f"{model.shape}"
        )
    if weights.shape != (M, n, 3, 3):
        raise ShapeError(
            field="weights", value=f"shape {weights.shape}", expected=f"{(M, n, 3, 3)}"
        )
    for name, a in (("T0", T0), ("model_points", model), ("measured", measured)):
        if not np.all(np.isfinite(a)):
            raise InputError(field=name, value="non-finite entries", expected="finite values")
    if not np.all(np.isfinite(weights)):
        raise InputError(field="weights", value="non-finite entries", expected="finite values")


def exp_so3_batch(rotvecs: Array) -> Array:
    """Rotation matrices (M, 3, 3) of rotation vectors (M, 3) [rad]: Rodrigues' formula as
    :func:`planning.se3.exp_so3`, vectorised, written ``I + (sin θ/θ) K + 2 (sin(θ/2)/θ)² K²``
    (``K = [w]×``) so that it has no cancellation and no 0/0 at small angles."""
    w = np.asarray(rotvecs, dtype=float)
    th = np.sqrt((w * w).sum(axis=1)) + 1e-300
    s = (np.sin(th) / th)[:, None, None]
    h = (np.sin(0.5 * th) / th)[:, None, None]
    K = (w @ _CROSS).reshape(-1, 3, 3)
    return _EYE + s * K + (2.0 * h * h) * (K @ K)


def cayley_batch(rotvecs: Array) -> Array:
    """The Cayley map of rotation vectors (M, 3) [rad]: ``(I − C)⁻¹ (I + C)``, ``C = [w/2]×``,
    in closed form ``I + 2 (C + C²)/(1 + |w/2|²)``.  Exactly orthonormal and equal to
    :func:`exp_so3_batch` to second order (|error| ≈ θ³/12); the Gauss–Newton update uses
    it (fewer operations; the iteration's fixed point does not depend on the map)."""
    return _cayley(np.asarray(rotvecs, dtype=float))


def _cayley(w: Array) -> Array:
    """:func:`cayley_batch` of a float (M, 3) array [rad] (no conversion)."""
    C = (w @ _HALF_CROSS).reshape(-1, 3, 3)
    s = 2.0 / (1.0 + 0.25 * (w * w).sum(axis=1))
    return _EYE + s[:, None, None] * (C + C @ C)


def _jacobian(q: Array) -> Array:
    """Point Jacobians ``[−[q]×, I]`` (M, n, 3, 6) of the points ``q = R m`` (M, n, 3)."""
    J = np.empty((*q.shape, 6))
    J[..., :3] = (q @ _NEG_CROSS).reshape(*q.shape, 3)
    J[..., 3:] = _EYE
    return J


def normal_equations(
    R: Array, t: Array, model: Array, measured: Array, weights: Array
) -> tuple[Array, Array, Array]:
    """Gauss–Newton system of the batch: ``H = Σ Jᵢᵀ Wᵢ Jᵢ`` (M, 6, 6), ``g = Σ Jᵢᵀ Wᵢ rᵢ``
    (M, 6) and the cost ``E`` (M,) at poses ``R`` (M, 3, 3), ``t`` (M, 3); residuals
    ``rᵢ = pᵢ − (R mᵢ + t)``, ``Jᵢ = [−[R mᵢ]×, I]`` (so ``∂E/∂(ω, δt) = −2 g``)."""
    M, n = model.shape[:2]
    q = model @ R.transpose(0, 2, 1)
    res = measured - q - t[:, None, :]
    J = _jacobian(q)
    WJt = (weights @ J).reshape(M, 3 * n, 6).transpose(0, 2, 1)
    H = WJt @ J.reshape(M, 3 * n, 6)
    g = (WJt @ res.reshape(M, 3 * n, 1))[..., 0]
    E = np.einsum("mnk,mnkl,mnl->m", res, weights, res)
    return H, g, E


try:  # the gufunc behind np.linalg.solve: NaN for a singular system instead of raising,
    # without the wrapper's checks (a third of its cost on the tracker's 6×6 systems)
    from numpy.linalg import _umath_linalg

    _GUFUNC_SOLVE = _umath_linalg.solve
    _SOLVE_F64 = functools.partial(_GUFUNC_SOLVE, signature="dd->d")
except (ImportError, AttributeError):  # pragma: no cover - another numpy layout
    _GUFUNC_SOLVE = _SOLVE_F64 = None


def _solve(H: Array, g: Array) -> Array:
    """``H⁻¹ g`` per marker (M, 6, 1); NaN for a singular system."""
    if _GUFUNC_SOLVE is not None:
        with np.errstate(all="ignore"):
            return _GUFUNC_SOLVE(H, g, signature="dd->d")
    try:
        return np.linalg.solve(H, g)
    except np.linalg.LinAlgError:  # one singular system: solve them one by one
        out = np.full_like(g, np.nan)
        for m in range(len(g)):
            try:
                out[m] = np.linalg.solve(H[m], g[m])
            except np.linalg.LinAlgError:
                pass
        return out


def gauss_newton(
    T0: Array,
    model: Array,
    measured: Array,
    weights: Array,
    iterations: int,
    J: Array | None = None,
) -> tuple[Array, Array]:
    """The Gauss–Newton loop of :func:`refine_poses` (inputs not checked: the tracker's
    inner loop, :class:`PoseRefiner` and :mod:`navigation.tracking.windowed`): the refined
    poses (M, 4, 4) and the residuals (M, n, 3) [m] at them.  ``J``: a (M, n, 3, 6) buffer
    whose translation block is ``I`` (reused across frames).  Few, batched numpy calls: the
    tracker runs this on every frame."""
    M, n = model.shape[:2]
    if J is None:
        J = _jacobian(np.zeros((M, n, 3)))
    Jr = J[..., :3]  # the rotation block, rewritten at each step
    Jf = J.reshape(M, 3 * n, 6)
    R = T0[:, :3, :3]
    t = T0[:, None, :3, 3]
    ok = None  # markers whose steps all passed (None: all of them so far)
    solve = _solve if _GUFUNC_SOLVE is None else _SOLVE_F64
    with np.errstate(all="ignore"):  # a singular system: NaN, not a warning (entered once)
        for _ in range(iterations):
            q = model @ R.transpose(0, 2, 1)  # R m_i
            Jr[...] = (q @ _NEG_CROSS).reshape(M, n, 3, 3)
            WJt = (weights @ J).reshape(M, 3 * n, 6).transpose(0, 2, 1)
            delta = solve(WJt @ Jf, WJt @ (measured - q - t).reshape(M, 3 * n, 1))[..., 0]
            small = np.abs(delta) <= MAX_STEP  # False for NaN too
            if ok is not None or not small.all():
                step_ok = small.all(axis=1)
                ok = step_ok if ok is None else ok & step_ok
                delta[~ok] = 0.0
            R = _cayley(delta[:, :3]) @ R
            t = t + delta[:, None, 3:]
    if ok is not None and not ok.all():  # those keep their start pose
        R = np.where(ok[:, None, None], R, T0[:, :3, :3])
        t = np.where(ok[:, None, None], t, T0[:, None, :3, 3])
    out = T0.copy()
    out[:, :3, :3] = R
    out[:, :3, 3] = t[:, 0]
    return out, measured - model @ R.transpose(0, 2, 1) - t


def refine_poses(
    T0: Array,
    model_points: Array,
    measured: Array,
    weights: Array,
    iterations: int = 2,
) -> Array:
    """Gauss–Newton on the weighted fit (module docstring) from the poses ``T0`` (M, 4, 4)
    [m]: ``model_points`` (M, n, 3) in each marker's frame, ``measured`` (M, n, 3) in
    ``cam``, ``weights`` (M, n, 3, 3) [1/m²] (zero for padding points).  Returns the refined
    poses (M, 4, 4); a marker whose system is singular or whose step exceeds
    :data:`MAX_STEP` keeps its ``T0``."""
    T0 = np.asarray(T0, dtype=float)
    model = np.asarray(model_points, dtype=float)
    meas = np.asarray(measured, dtype=float)
    W = np.asarray(weights, dtype=float)
    _check(T0, model, meas, W)
    if not (isinstance(iterations, int) and iterations >= 1):
        raise InputError(field="iterations", value=iterations, expected="an integer ≥ 1")
    return gauss_newton(T0, model, meas, W, iterations)[0]


def refine_pose(
    T0: Array, model_points: Array, measured: Array, weights: Array, iterations: int = 2
) -> Array:
    """:func:`refine_poses` for one marker: ``T0`` (4, 4), ``model_points`` / ``measured``
    (n, 3), ``weights`` (n, 3, 3)."""
    T0 = np.asarray(T0, dtype=float)
    if T0.shape != (4, 4):
        raise ShapeError(field="T0", value=f"shape {T0.shape}", expected="(4, 4)")
    return refine_poses(
        T0[None],
        np.asarray(model_points, dtype=float)[None],
        np.asarray(measured, dtype=float)[None],
        np.asarray(weights, dtype=float)[None],
        iterations,
    )[0]


class PoseRefiner:
    """Re-fits every stereo pose of a frame in one batch (the tracker's ``refine_poses``).

    ``markers``: the known geometries; ``noise``: the rig's :class:`RayNoise`;
    ``iterations``: Gauss–Newton steps from the SVD pose.  Called with ``poses`` (name →
    :class:`MarkerPose`), ``point_index`` (name → indices into ``points`` of the LEDs in the
    pose's ``leds_used``, same order) and ``points`` (K, 3) [m, ``cam``], it returns the
    poses with the refined ones replaced: missing, ambiguous and monocular poses, poses of
    unknown markers and poses from fewer than 3 points are passed through; refined ones keep
    status, LEDs and timestamp, with the RMS [m] of the refined fit."""

    def __init__(
        self, markers: Sequence[MarkerGeometry], noise: RayNoise, iterations: int = 2
    ) -> None:
        if not isinstance(noise, RayNoise):
            raise InputError(field="noise", value=type(noise).__name__, expected="a RayNoise")
        if not (isinstance(iterations, int) and iterations >= 1):
            raise InputError(field="iterations", value=iterations, expected="an integer ≥ 1")
        self.geometries = {m.name: m for m in markers}
        self.noise = noise
        self.iterations = iterations
        self._models: dict[tuple, tuple] = {}  # LED sets → model, mask, Jacobian buffer

    def _model(self, key: tuple) -> tuple[Array, Array | None, Array]:
        """Stacked model points (M, n, 3) of ``key`` = ((name, leds_used), ...), the padding
        mask (M, n) (``None``: no padding) and a Jacobian buffer (M, n, 3, 6); cached."""
        got = self._models.get(key)
        if got is None:
            n = max(len(leds) for _, leds in key)
            model = np.zeros((len(key), n, 3))
            mask = np.zeros((len(key), n))
            for k, (name, leds) in enumerate(key):
                model[k, : len(leds)] = self.geometries[name].leds[list(leds)]
                mask[k, : len(leds)] = 1.0
            if len(self._models) > 512:
                self._models.clear()
            J = _jacobian(np.zeros((len(key), n, 3)))
            got = self._models[key] = (model, None if mask.all() else mask, J)
        return got

    def __call__(
        self,
        poses: Mapping[str, MarkerPose],
        point_index: Mapping[str, Sequence[int]],
        points: Array,
    ) -> dict[str, MarkerPose]:
        out = dict(poses)
        todo = [
            mp
            for name, mp in poses.items()
            if mp.has_pose
            and mp.status is not MarkerStatus.MONOCULAR
            and name in self.geometries
            and len(mp.leds_used) >= 3
            and len(point_index.get(name, ())) == len(mp.leds_used)
        ]
        if not todo:
            return out
        model, mask, J = self._model(tuple((mp.name, mp.leds_used) for mp in todo))
        n = model.shape[1]
        rows = [tuple(point_index[mp.name]) for mp in todo]
        if mask is not None:  # pad with a repeated point of zero weight
            rows = [r + r[:1] * (n - len(r)) for r in rows]
        meas = np.asarray(points, dtype=float)[rows]
        W = self.noise.weights(meas)
        if mask is not None:
            W *= mask[..., None, None]
        T0 = np.array([mp.T_cam_marker for mp in todo], dtype=float)
        T, res = gauss_newton(T0, model, meas, W, self.iterations, J)
        sq = (res * res).sum(axis=2)
        if mask is None:
            rms = np.sqrt(sq.mean(axis=1)).tolist()
        else:
            rms = np.sqrt((sq * mask).sum(axis=1) / mask.sum(axis=1)).tolist()
        for k, mp in enumerate(todo):
            out[mp.name] = MarkerPose(mp.name, mp.status, T[k], rms[k], mp.leds_used, mp.timestamp)
        return out


def refine_markers(
    poses: Mapping[str, MarkerPose],
    point_index: Mapping[str, Sequence[int]],
    points: Array,
    geometries: Sequence[MarkerGeometry],
    noise: RayNoise,
    iterations: int = 2,
) -> dict[str, MarkerPose]:
    """One frame through a :class:`PoseRefiner` of ``geometries`` (see there)."""
    return PoseRefiner(geometries, noise, iterations)(poses, point_index, points)


__all__ = [
    "MAX_STEP",
    "PoseRefiner",
    "RayNoise",
    "cayley_batch",
    "exp_so3_batch",
    "gauss_newton",
    "normal_equations",
    "point_weights",
    "refine_markers",
    "refine_pose",
    "refine_poses",
]
