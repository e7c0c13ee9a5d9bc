"""Rigid transforms in one place.

Convention (DESIGN.md): ``T_a_b`` is the pose of frame ``b`` expressed in frame
``a``, so ``p_a = T_a_b @ p_b`` and ``T_a_c = T_a_b @ T_b_c``.  Transforms are
4×4 ``float64`` arrays, translations in metres, angles in radians.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from planning.errors import ShapeError, TransformError

Array = NDArray[np.float64]

#: Default tolerance on ``R.T @ R - I`` for :func:`validate_transform`.
ORTHO_TOL = 1e-6


def as_array(value: ArrayLike, shape: tuple[int | None, ...], name: str) -> Array:
    """Convert ``value`` to a finite float64 array of ``shape`` (``None`` = any length).

    Raises :class:`ShapeError` naming ``name`` on a wrong shape, non-numeric or
    non-finite data.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ShapeError(
            str(exc), field=name, value=value, expected=f"numeric array of shape {shape}"
        ) from None
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        want = "×".join("N" if s is None else str(s) for s in shape)
        raise ShapeError(field=name, value=f"shape {arr.shape}", expected=f"shape {want}")
    if not np.all(np.isfinite(arr)):
        raise ShapeError(field=name, value=arr, expected="finite values (no NaN/inf)")
    return arr


def make_transform(
    rotation: ArrayLike | Rotation | None = None, translation: ArrayLike = (0, 0, 0)
) -> Array:
    """Build a 4×4 transform from a 3×3 rotation (or scipy ``Rotation``) and a translation [m]."""
    T = np.eye(4)
    if rotation is not None:
        if isinstance(rotation, Rotation):
            T[:3, :3] = rotation.as_matrix()
        else:
            T[:3, :3] = as_array(rotation, (3, 3), "rotation")
    T[:3, 3] = as_array(translation, (3,), "translation")
    return T


def from_rotvec(rotvec: ArrayLike, translation: ArrayLike = (0, 0, 0)) -> Array:
    """Transform from an axis-angle vector [rad] and a translation [m]."""
    return make_transform(Rotation.from_rotvec(as_array(rotvec, (3,), "rotvec")), translation)


def exp_so3(rotvec: ArrayLike) -> Array:
    """Rotation matrix of a rotation vector [rad] (Rodrigues' formula).

    Scalar arithmetic: this runs in simulation inner loops, where scipy's ``Rotation``
    costs tens of µs per call.
    """
    x, y, z = (float(v) for v in np.asarray(rotvec, dtype=np.float64).ravel()[:3])
    th = math.sqrt(x * x + y * y + z * z)
    if th < 1e-12:
        return np.eye(3)
    kx, ky, kz = x / th, y / th, z / th
    s, c = math.sin(th), math.cos(th)
    v = 1.0 - c
    return np.array(
        (
            (c + kx * kx * v, kx * ky * v - kz * s, kx * kz * v + ky * s),
            (ky * kx * v + kz * s, c + ky * ky * v, ky * kz * v - kx * s),
            (kz * kx * v - ky * s, kz * ky * v + kx * s, c + kz * kz * v),
        )
    )


def log_so3(R: ArrayLike) -> Array:
    """Rotation vector [rad] of a rotation matrix (any angle; inverse of :func:`exp_so3`)."""
    R = np.asarray(R, dtype=np.float64)
    c = (float(np.trace(R)) - 1.0) / 2.0
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if c < -0.99:  # near π the antisymmetric part vanishes: use the full algorithm
        return Rotation.from_matrix(R).as_rotvec()
    s = 0.5 * math.sqrt(float(v @ v))  # sin θ
    th = math.atan2(s, c)
    return v * (0.5 if s < 1e-12 else th / (2.0 * s))


def invert(T: ArrayLike) -> Array:
    """Inverse of a rigid transform: ``inv(T_a_b) = T_b_a`` (closed form, no matrix inverse)."""
    T = np.asarray(T, dtype=np.float64)
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def compose(*transforms: ArrayLike) -> Array:
    """Product ``T_0 @ T_1 @ ...`` of rigid transforms (left to right)."""
    out = np.eye(4)
    for T in transforms:
        out = out @ np.asarray(T, dtype=np.float64)
    return out


def apply(T: ArrayLike, points: ArrayLike) -> Array:
    """Map points ``p_b`` (shape (3,) or (N, 3)) to ``p_a = T_a_b @ p_b``."""
    T = np.asarray(T, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    return p @ T[:3, :3].T + T[:3, 3]


def validate_transform(T: ArrayLike, name: str = "T", tol: float = ORTHO_TOL) -> Array:
    """Check that ``T`` is a finite 4×4 rigid transform and return it as float64.

    Raises :class:`TransformError` naming ``name`` when the shape is wrong, an
    entry is NaN/inf, the last row is not ``[0, 0, 0, 1]``, the rotation block is
    not orthonormal within ``tol`` or is a reflection (det = −1).
    """
    try:
        arr = as_array(T, (4, 4), name)
    except ShapeError as exc:
        raise TransformError(
            exc.detail, field=name, value=exc.value, expected=exc.expected
        ) from None
    if not np.allclose(arr[3], (0.0, 0.0, 0.0, 1.0), atol=tol):
        raise TransformError(field=f"{name}[3]", value=arr[3], expected="[0, 0, 0, 1]")
    R = arr[:3, :3]
    ortho = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if ortho > tol:
        raise TransformError(
            field=name,
            value=f"max|RᵀR−I| = {ortho:.3g}",
            expected=f"an orthonormal rotation block (≤ {tol:g})",
        )
    if np.linalg.det(R) < 0:
        raise TransformError(field=name, value="det(R) = −1", expected="a proper rotation (det +1)")
    return arr


def orthonormalize(R: ArrayLike) -> Array:
    """Closest proper rotation to ``R`` in the Frobenius norm (SVD projection)."""
    U, _, Vt = np.linalg.svd(np.asarray(R, dtype=np.float64))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def mean_transform(Ts: ArrayLike) -> Array:
    """The chordal mean of rigid transforms ``Ts`` (N, 4, 4): the rotations' sum projected on
    the closest rotation (:func:`orthonormalize`), the translations averaged."""
    T = np.asarray(Ts, dtype=np.float64)
    return make_transform(orthonormalize(T[:, :3, :3].sum(axis=0)), T[:, :3, 3].mean(axis=0))


def rotation_angle(R: ArrayLike) -> float:
    """Angle [rad] of a rotation matrix (or of the rotation block of a 4×4)."""
    R = np.asarray(R, dtype=np.float64)[:3, :3]
    c = (np.trace(R) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def rotation_distance(T1: ArrayLike, T2: ArrayLike) -> float:
    """Angle [rad] of the relative rotation between two poses."""
    R1 = np.asarray(T1, dtype=np.float64)[:3, :3]
    R2 = np.asarray(T2, dtype=np.float64)[:3, :3]
    return rotation_angle(R1.T @ R2)


def angle_between(u: ArrayLike, v: ArrayLike) -> float:
    """Angle [rad] between two 3-vectors (robust near 0 and π)."""
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    return float(np.arctan2(np.linalg.norm(np.cross(u, v)), np.dot(u, v)))


def random_transform(
    rng: np.random.Generator, max_angle: float = np.pi, max_translation: float = 0.1
) -> Array:
    """A seeded random rigid transform: rotation angle ≤ ``max_angle`` [rad],
    translation uniform in a cube of half-size ``max_translation`` [m]."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(0.0, max_angle)
    t = rng.uniform(-max_translation, max_translation, size=3)
    return from_rotvec(axis * angle, t)


def frame_from_z(
    z_axis: ArrayLike, origin: ArrayLike = (0, 0, 0), hint: ArrayLike = (1, 0, 0)
) -> Array:
    """A transform whose z axis is ``z_axis`` and origin ``origin``; the roll is fixed
    deterministically by projecting ``hint`` (falling back to another axis when
    ``hint`` is parallel to ``z``)."""
    z = as_array(z_axis, (3,), "z_axis")
    n = np.linalg.norm(z)
    if n < 1e-12:
        raise TransformError(field="z_axis", value=z, expected="a non-zero vector")
    z = z / n
    candidates: Iterable[ArrayLike] = (hint, (1, 0, 0), (0, 1, 0))
    for h in candidates:
        h = np.asarray(h, dtype=np.float64)
        x = h - np.dot(h, z) * z
        if np.linalg.norm(x) > 1e-6:
            break
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_transform(np.column_stack([x, y, z]), origin)


def to_mm(T: ArrayLike) -> Array:
    """Copy of ``T`` with the translation in millimetres (for I/O and display only)."""
    out = np.array(T, dtype=np.float64)
    out[:3, 3] *= 1000.0
    return out


def from_mm(T: ArrayLike) -> Array:
    """Copy of ``T`` with a translation given in millimetres converted to metres."""
    out = np.array(T, dtype=np.float64)
    out[:3, 3] /= 1000.0
    return out
