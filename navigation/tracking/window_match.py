"""The tracking mode's association of spots to predicted LEDs, and its stereo pairs
(:mod:`navigation.tracking.windowed`, steps 4 and the triangulation).

Few, batched numpy calls on a few dozen spots: both images in one batch, every tracked
marker at once (the per-call cost, not the arithmetic, is what a frame pays here).
"""

from __future__ import annotations

import cv2
import numpy as np

from navigation.tracking.window_kernels import associate_kernel
from navigation.vision import kernels
from navigation.vision.camera import StereoRig
from planning.se3 import Array

_FAR = 1e9


def associate(
    pred: Array,
    ok_led: np.ndarray,
    margin2: Array,
    left: Array,
    right: Array,
    blob_px: float,
    match_px: float,
) -> np.ndarray:
    """(2, J, n) spot index in the left / right image of each predicted LED image ``pred``
    (2, J, n, 2) [px], −1 for none: ``ok_led`` (J·n,) the LED rows that exist, ``margin2``
    (J·n,) each LED's squared search radius [px²], ``left`` / ``right`` the spots' centroids
    (·, 2) [px].

    Each LED takes its nearest spot within its margin; the marker's shift is the median
    of those offsets per image; an LED keeps its spot when that lies within ``blob_px`` of
    its shifted prediction and the next spot is ``match_px`` farther than it; a spot
    claimed by two LEDs goes to none."""
    if kernels.enabled():
        return associate_kernel(pred, ok_led, margin2, left, right, blob_px, match_px)
    _, J, n = pred.shape[:3]
    L = J * n
    nl, nr = len(left), len(right)
    nb = max(nl, nr)
    cen = np.full((2, nb, 2), _FAR)
    cen[0, :nl] = left
    cen[1, :nr] = right
    p = pred.reshape(2, L, 2)
    d = p[:, :, None, :] - cen[:, None]
    d *= d
    d2 = d[..., 0] + d[..., 1]  # (2, L, B)
    near = d2.argmin(axis=2)
    if nb > 1:
        two = np.partition(d2, 1, axis=2)
        best = two[..., 0]
    else:
        best = d2[..., 0]
    ok = best <= margin2
    ok &= ok_led
    # the marker's shift: the median offset of its LEDs' nearest spots (NaN sorts last)
    off = cen[_SIDES, near] - p
    off[~ok] = np.nan
    off = off.reshape(2, J, n, 2)
    srt = np.sort(off, axis=2)
    cnt = ok.reshape(2, J, n).sum(axis=2)
    j_ = _ROWS[:, :J]
    med = srt[_SIDES, j_, (np.maximum(cnt, 1) - 1) // 2]
    med += srt[_SIDES, j_, cnt // 2]
    med *= 0.5
    dev = off - med[:, :, None, :]
    dev *= dev
    ok &= (dev[..., 0] + dev[..., 1] <= blob_px * blob_px).reshape(2, L)
    if nb > 1:  # and the nearest clearly nearer than the next
        lim = np.sqrt(best)
        lim += match_px
        ok &= two[..., 1] >= lim * lim
    # a spot claimed by two LEDs goes to none
    key = near + _OFFSET * nb
    counts = np.bincount(key[ok], minlength=2 * nb)
    ok &= counts[key] == 1
    return np.where(ok, near, -1).reshape(2, J, n)


class StereoPairs:
    """The rig's rectification, for pairing spots already associated to LEDs: both images'
    centroids rectified as :func:`navigation.vision.stereo.rectified_pixels` does (the
    same ``cv2.undistortPoints`` per point, so the same numbers), with the epipolar and
    depth tests of the matcher."""

    def __init__(
        self, rig: StereoRig, epipolar_tol_px: float, depth_range: tuple[float, float]
    ) -> None:
        self.rig = rig
        rect = rig.rectification
        self.axis = rect.axis
        self.tol = float(epipolar_tol_px)
        z0, z1 = depth_range
        self.d_lo, self.d_hi = sorted((rect.fb / z1, rect.fb / z0))
        self._args = [
            (*rig._rectify_args[side], cam.undistort_criteria)
            for side, cam in (("left", rig.left), ("right", rig.right))
        ]

    def rectify(self, px: Array, side: int) -> Array:
        """Rectified pixels (N, 2), disparity axis first, of distorted pixels (N ≥ 1, 2)."""
        K, D, Rr, Pr, crit = self._args[side]
        out = cv2.undistortPoints(px[:, None, :], K, D, R=Rr, P=Pr, criteria=crit)
        out = out.reshape(-1, 2)
        return out[:, ::-1] if self.axis == 1 else out

    def good(self, rl: Array, rr: Array) -> np.ndarray:
        """(N,) whether rectified pairs meet the epipolar tolerance and the depth range."""
        disp = rl[:, 0] - rr[:, 0]
        ok = np.abs(rl[:, 1] - rr[:, 1]) <= self.tol
        ok &= disp >= self.d_lo
        ok &= disp <= self.d_hi
        return ok


_SIDES = np.arange(2)[:, None]
_ROWS = np.arange(4096)[None, :]
_OFFSET = np.array([[0], [1]])


__all__ = ["StereoPairs", "associate"]
