"""The simulated camera's spot-centroid bias: the figure
:data:`navigation.guidance.navigator.CENTROID_BIAS_PX` states.

With no centroid noise (the ideal error model) a rendered LED spot is still found off its
true image point: the spot is sampled on pixels, thresholded and weighted by its intensity
above the threshold (:mod:`navigation.vision.blobs`), which pulls the centroid toward pixel
centres by an amount that depends on where the spot falls within its pixel (pixel-locking).
A spot that stays at the same sub-pixel position is found at the same wrong place every
frame — only the read and shot noise (≈ 0.003 px) changes — so a still marker carries a pose
error that no filter averages, and that changes once the marker has moved by about a pixel.

:func:`centroid_bias` measures it in the ideal world of a seed: the patient, handpiece and
digitizer markers in their working poses, each shifted by up to ``shift`` in ``cam`` (many
sub-pixel positions), rendered, their spots detected with the tracker's detector and matched
to the renderer's exact spot centres.  Run ``python -m navigation.sim.centroid_bias [seed
frames]``.  Units: px (m for ``shift``).
"""

from __future__ import annotations

import json
import sys
from typing import Any

import numpy as np

from navigation.sim.error_model import ErrorModel
from navigation.sim.world import SimWorld
from navigation.vision.blobs import detect_blobs
from planning.errors import InputError

#: Largest distance [px] of a detected centroid from the spot it is matched to.
MATCH_PX = 1.0


def _working_poses(world: SimWorld) -> dict[str, np.ndarray]:
    """Each marker's pose in the working layout: patient at rest, the handpiece with its tip
    at the planned entry, the digitizer on the first fiducial."""
    name = world.phantom.plan.fiducial_names[0]
    return {
        "patient": world.T_cam_patient(0.0),
        "tool": world.T_cam_tool(world.T_cam_jaw0 @ world.T_ct_tip_working()),
        "digitizer": world.digitizer_pose_at(world.fiducial_truth(name), 0.0),
    }


def centroid_bias(seed: int = 0, frames: int = 40, shift: float = 2e-3) -> dict[str, Any]:
    """Detected − true spot centre [px] over ``frames`` random placements of each marker
    (module docstring): per-axis mean and σ over all spots of both images, and the count."""
    if not (isinstance(frames, int) and frames >= 2):
        raise InputError(field="frames", value=frames, expected="an integer ≥ 2")
    if not (0.0 < shift <= 0.01):
        raise InputError(field="shift", value=shift, expected="0–10 mm [m]")
    world = SimWorld.default(seed, None, 0.0, errors=ErrorModel.ideal())
    blob_cfg = world.tracker().config.blob
    rng = np.random.default_rng([int(seed), 0xCB1A5])
    errors = []
    for role, T0 in _working_poses(world).items():
        for _ in range(frames):
            T = T0.copy()
            T[:3, 3] += rng.uniform(-shift, shift, 3)
            leds, normals, hidden = world.leds({role: T})
            exact = world.camera.render_points(leds, normals, hidden)
            frame = world.camera.render(leds, normals, hidden)
            for image, px in ((frame.left, exact.left_px), (frame.right, exact.right_px)):
                found = detect_blobs(image, blob_cfg).centroids
                for p in px[np.all(np.isfinite(px), axis=1)]:
                    d = np.linalg.norm(found - p, axis=1) if len(found) else np.array([np.inf])
                    if d.min() <= MATCH_PX:
                        errors.append(found[int(d.argmin())] - p)
    e = np.asarray(errors)
    if len(e) < 10:
        raise InputError(field="spots", value=len(e), expected="≥ 10 matched spots")
    return {
        "sigma_px": [float(v) for v in e.std(axis=0)],
        "mean_px": [float(v) for v in e.mean(axis=0)],
        "max_px": float(np.abs(e).max()),
        "spots": len(e),
    }


def main(argv: list[str] | None = None) -> None:
    """``python -m navigation.sim.centroid_bias [seed frames]``: the figures as JSON."""
    args = sys.argv[1:] if argv is None else argv
    seed = int(args[0]) if args else 0
    frames = int(args[1]) if len(args) > 1 else 40
    print(json.dumps(centroid_bias(seed, frames), indent=2))


if __name__ == "__main__":
    main()


__all__ = ["centroid_bias", "main"]
