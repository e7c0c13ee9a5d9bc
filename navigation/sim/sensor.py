"""The sensor of the simulated IR camera: background, shot and read noise, 8-bit quantisation.

The sensor half of :mod:`navigation.sim.camera` (the optics half is :mod:`navigation.sim.spots`).
A pixel with signal ``s`` [gray levels] reads

    ``clip(rint(s + √(s / e) · N₁ + background + read_noise · N₂), 0, min(saturation, 255))``

(``e`` = ``electrons_per_level``; ``N₁`` only with ``shot_noise`` and where ``s > 0``), with
``N₁, N₂`` independent standard normals.  Where the read-noise ``N₂`` comes from is the
config's ``noise_pool``:

* ``0`` — *fresh*: a new full-frame field every frame (the exact model; one
  ``standard_normal(H, W)`` per image dominates the cost, ≈ 3 ms of a ≈ 10 ms frame);
* ``P ≥ 1`` — *pooled*: ``P`` fields of ``(H + 32) × (W + 32)`` drawn once per camera
  (``background + read_noise · N₂`` in float32, and its quantisation); each frame takes one
  at random, shifted by a random ``(dy, dx)`` in ``[0, 32)²``, copies its quantised window as
  the image and recomputes only the lit pixels.  Within a frame the statistics are those of
  the fresh path (independent Gaussian pixels of σ = ``read_noise``); across frames the noise
  is not independent (a pixel takes one of ``32² · P`` values) — below the blob threshold and
  around bright spots it changes nothing a tracker measures.  The float32 storage rounds
  ``background + noise`` to ≈ 1e-6 gray levels, which moves a quantised level only at an
  exact ``.5`` tie.

Units: gray levels, px.
"""

from __future__ import annotations

import numpy as np

from navigation.sim.camera_config import SimCameraConfig
from planning.se3 import Array

#: Margin [px] of the pooled noise fields around the image (the range of the random shift).
NOISE_POOL_PAD = 32


class SimSensor:
    """One camera's sensor of ``width × height`` px (module docstring).

    ``rng`` draws the pooled fields at construction (none with ``noise_pool = 0``); every
    exposure takes the generator to draw from, so the camera keeps one seeded stream.
    """

    def __init__(
        self, config: SimCameraConfig, width: int, height: int, rng: np.random.Generator
    ) -> None:
        self.config = config
        self.width, self.height = int(width), int(height)
        self.top = min(config.saturation, 255.0)
        self._pool: tuple[np.ndarray, np.ndarray] | None = None
        if config.noise_pool > 0:
            pad = NOISE_POOL_PAD
            shape = (config.noise_pool, self.height + pad, self.width + pad)
            f = np.full(shape, config.background, dtype=np.float32)
            if config.read_noise > 0:
                f += config.read_noise * rng.standard_normal(shape, dtype=np.float32)
            q = np.clip(np.rint(f), 0, self.top).astype(np.uint8)
            self._pool = (f, q)

    @property
    def pooled(self) -> bool:
        """Read noise from the pre-drawn pool (``noise_pool ≥ 1``)."""
        return self._pool is not None

    def expose(self, flat: np.ndarray, val: Array, rng: np.random.Generator) -> np.ndarray:
        """The (H, W) uint8 image of a sparse signal: ``val`` [gray levels] at the sorted
        unique flat pixel indices ``flat`` (:mod:`navigation.sim.spots`), 0 elsewhere."""
        H, W = self.height, self.width
        if self._pool is None:
            if self.config.shot_noise:
                val = self._shot(val, rng)
            dense = np.zeros(H * W)
            dense[flat] = val
            return self._read_out(dense.reshape(H, W), rng)
        f, q = self._pool
        i = int(rng.integers(len(q)))
        dy, dx = (int(v) for v in rng.integers(0, NOISE_POOL_PAD, 2))
        img = q[i, dy : dy + H, dx : dx + W].copy()
        if len(flat):
            if self.config.shot_noise:
                val = self._shot(val, rng)
            yy, xx = np.divmod(flat, W)
            val = val + f[i, yy + dy, xx + dx]
            img.ravel()[flat] = np.clip(np.rint(val), 0.0, self.top)
        return img

    def expose_dense(self, signal: Array, rng: np.random.Generator) -> np.ndarray:
        """The uint8 image of a full-frame ``signal`` (H, W) [gray levels ≥ 0], always with a
        fresh read-noise field (chessboards: every pixel is lit)."""
        img = self._shot(signal, rng) if self.config.shot_noise else signal
        return self._read_out(img, rng)

    def _shot(self, val: Array, rng: np.random.Generator) -> Array:
        """Photon shot noise on the lit (> 0) entries, drawn in index order."""
        pos = val > 0
        out = val.copy()
        out[pos] += np.sqrt(val[pos] / self.config.electrons_per_level) * rng.standard_normal(
            int(pos.sum())
        )
        return out

    def _read_out(self, img: Array, rng: np.random.Generator) -> np.ndarray:
        """Background, a fresh read-noise field, quantisation and saturation."""
        cfg = self.config
        img = img + cfg.background
        if cfg.read_noise > 0:
            img += cfg.read_noise * rng.standard_normal(img.shape, dtype=np.float32)
        return np.clip(np.rint(img), 0.0, self.top).astype(np.uint8)


__all__ = ["NOISE_POOL_PAD", "SimSensor"]
