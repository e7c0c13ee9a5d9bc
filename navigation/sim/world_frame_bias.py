"""The project's own measurement of the tracked patient frame's systematic error against a
tracked tip: the figure :class:`navigation.procedure.config.ProcedureConfig` states as
``patient_rotation_spec`` / ``patient_translation_spec``.

In each seeded world (the realistic error model with the centroid noise, the CT localisation and
the stent's reseating switched off, so that only what does not average remains: the markers'
LEDs as built and the tracker's rig from the project's own stereo calibration) the digitizer is
held on every stent bead with its TRUE tip offset, one frame each, and each bead is measured in
the patient-marker frame by eq. 2.  The rigid motion that best maps the true beads onto the
measured ones is what a registration would absorb; applied at the planned entry it gives that
world's shared target error ``e`` at the lever ``r`` (the entry from the patient marker's LED
centroid).  Over the worlds:

* ``sigma_translation`` = RMS of ``e`` along ``r̂`` (a rotation about the marker cannot move the
  target along its lever, so that part is translation);
* ``sigma_rotation`` from the rest: ``E|e⊥|² = 2 σ_t² + 2 σ_θ² |r|²``.

Run ``python -m navigation.sim.world_frame_bias [first last]`` (seeds, default 100 124: not the
seeds the tests check the prediction on).  Units: m, rad inside; mm and degrees printed.
"""

from __future__ import annotations

import json
import math
import sys
from typing import Any

import numpy as np

from navigation.calibration.digitize import tip_in_patient
from navigation.markers.rigid import rigid_fit
from navigation.sim.error_model import ErrorModel
from navigation.sim.world import SimWorld
from planning import se3
from planning.errors import InputError
from planning.phantom import PhantomSpec, make_phantom


def world_bias(seed: int, pen_tilt: float = math.radians(10.0)) -> tuple[np.ndarray, np.ndarray]:
    """``(e, r)`` of one seeded world [m, patient frame] (module docstring)."""
    phantom = make_phantom(PhantomSpec(stent="spread", n_fiducials=4, voxel=1e-3))
    errors = ErrorModel(
        centroid_noise_px=0.0, ct_localisation="exact", stent_reseat_mm=0.0, stent_reseat_deg=0.0
    )
    world = SimWorld.default(seed=seed, phantom=phantom, errors=errors)
    tracker = world.tracker()
    b = world.T_digitizer_dtip[:3, 3]
    T_pat_ct = se3.invert(world.T_ct_patient)
    pen = int(np.random.default_rng(seed).integers(2**32))
    measured, true = [], []
    for name in world.phantom.plan.fiducial_names:
        p_ct = world.fiducial_truth(name)
        T_dig = world.digitizer_pose_at(p_ct, 0.0, np.random.default_rng(pen), pen_tilt)
        res = tracker.process(world.render(0.0, {"digitizer": T_dig}))
        pat = res.markers[world.marker_name("patient")]
        dig = res.markers[world.marker_name("digitizer")]
        if not (pat.has_pose and dig.has_pose):
            raise InputError(field=f"world {seed} bead {name}", value="not tracked",
                             expected="both markers tracked")  # fmt: skip
        measured.append(tip_in_patient(pat.T_cam_marker, dig.T_cam_marker, b))
        true.append(se3.apply(T_pat_ct, p_ct))
    fit = rigid_fit(np.stack(measured), np.stack(true))  # true → measured
    target = se3.apply(T_pat_ct, world.implant.entry)
    e = se3.apply(fit.T_a_b, target) - target
    r = target - world.markers["patient"].leds.mean(axis=0)
    return e, r


def frame_bias(seeds: range) -> dict[str, Any]:
    """The stated figures from the worlds ``seeds`` (module docstring; mm, degrees)."""
    rows = [world_bias(s) for s in seeds]
    along, perp, lever = [], [], []
    for e, r in rows:
        u = r / np.linalg.norm(r)
        along.append(float(e @ u) ** 2)
        perp.append(float(np.sum((e - (e @ u) * u) ** 2)))
        lever.append(float(r @ r))
    s_t2 = float(np.mean(along))
    s_r2 = max(float(np.mean(perp)) - 2.0 * s_t2, 0.0) / (2.0 * float(np.mean(lever)))
    return {
        "worlds": len(rows),
        "target_error_mm_rms": math.sqrt(np.mean([e @ e for e, _ in rows])) * 1e3,
        "lever_mm_mean": float(np.mean(np.sqrt(lever)) * 1e3),
        "sigma_translation_mm": math.sqrt(s_t2) * 1e3,
        "sigma_rotation_deg": math.degrees(math.sqrt(s_r2)),
    }


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    first, last = (int(args[0]), int(args[1])) if len(args) == 2 else (100, 124)
    print(json.dumps(frame_bias(range(first, last)), indent=2))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())


__all__ = ["frame_bias", "main", "world_bias"]
