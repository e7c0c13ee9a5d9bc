"""Known-answer pivot poses shared by the procedure, station and ``case step`` tests."""

from __future__ import annotations

import math

import numpy as np

from planning import se3


def pivot_poses(
    divot: np.ndarray, b: np.ndarray, spread: float, n: int = 40, axis: np.ndarray | None = None
) -> list[np.ndarray]:
    """``n`` marker poses pivoting about ``divot`` with the tip ``b`` (marker frame) in it:
    a cone of half-angle ``spread`` [rad], or a spin of ``spread`` about ``axis``."""
    R0 = se3.from_rotvec([math.pi, 0.0, 0.0])[:3, :3]
    out = []
    for k in range(n):
        a = 2 * math.pi * k / n
        if axis is None:
            R = se3.from_rotvec(spread * np.array([math.cos(a), math.sin(a), 0.0]))[:3, :3] @ R0
        else:
            u = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
            R = R0 @ se3.from_rotvec(u * spread * math.sin(a))[:3, :3]
        out.append(se3.make_transform(R, divot - R @ b))
    return out
