"""``dentnav phantom --out DIR``: write the synthetic jaw phantom.

Writes ``DIR/ct/CT0001.dcm…`` (a CT Image Storage series), ``DIR/plan.json`` (implant
at 36, nerve canal, roots 35/37, fiducials) and ``DIR/fiducials.json``.  A non-empty
``DIR`` is refused unless ``--force``.

``--json`` keys: ``directory``, ``ct_dir``, ``slices``, ``series_uid``, ``plan``,
``fiducials``, ``voxel_mm``, ``dims`` (columns, rows, slices), ``fiducials_mm``
(name → [x, y, z]), ``seconds``.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from dentnav.cli._io import emit_json
from planning.errors import InputError
from planning.phantom import (
    BEADS,
    MAX_NOISE_HU,
    MAX_SEED,
    MAX_VOXELS,
    PhantomSpec,
    write_phantom,
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory")
    parser.add_argument("--force", action="store_true", help="write into a non-empty DIR")
    parser.add_argument("--voxel-mm", type=float, default=0.5, help="voxel pitch [mm] (0.5)")
    parser.add_argument("--fiducials", type=int, default=3, help="stent beads PLM1..n (3)")
    parser.add_argument("--noise-hu", type=float, default=20.0, help="noise σ [HU] (20)")
    parser.add_argument("--seed", type=int, default=0, help="noise seed (0)")
    parser.add_argument("--json", action="store_true", help="print JSON")


def _check_args(args: argparse.Namespace) -> None:
    """The flags in their own names and units, before anything is computed or written."""
    if not (math.isfinite(args.voxel_mm) and 0.1 <= args.voxel_mm <= 2.0):
        raise InputError(field="--voxel-mm", value=args.voxel_mm, expected="0.1–2 mm")
    n = int(np.prod([round(s * 1000.0 / args.voxel_mm) for s in PhantomSpec().size]))
    if n > MAX_VOXELS:
        raise InputError(
            field="--voxel-mm",
            value=f"{args.voxel_mm:g} mm, {n / 1e6:.0f} M voxels",
            expected=f"at most {MAX_VOXELS / 1e6:.0f} M voxels (a coarser --voxel-mm)",
        )
    if not 3 <= args.fiducials <= len(BEADS):
        raise InputError(
            field="--fiducials", value=args.fiducials, expected=f"3 to {len(BEADS)} beads"
        )
    if not (math.isfinite(args.noise_hu) and 0.0 <= args.noise_hu <= MAX_NOISE_HU):
        raise InputError(
            field="--noise-hu", value=args.noise_hu, expected=f"a finite σ 0–{MAX_NOISE_HU:g} HU"
        )
    if not 0 <= args.seed <= MAX_SEED:
        raise InputError(field="--seed", value=args.seed, expected=f"an integer 0–{MAX_SEED}")


def run(args: argparse.Namespace) -> int:
    _check_args(args)
    spec = PhantomSpec(
        voxel=args.voxel_mm / 1000.0,
        n_fiducials=args.fiducials,
        noise_hu=args.noise_hu,
        seed=args.seed,
    )
    t0 = time.perf_counter()
    files = write_phantom(args.out, spec, force=args.force)
    seconds = time.perf_counter() - t0
    from planning.plan import ImplantPlan

    fids = ImplantPlan.load(files.plan).to_dict()["fiducials_mm"]
    if args.json:
        emit_json(
            {
                "directory": str(files.directory),
                "ct_dir": str(files.ct_dir),
                "slices": len(files.slices),
                "series_uid": files.series_uid,
                "plan": str(files.plan),
                "fiducials": str(files.fiducials),
                "voxel_mm": args.voxel_mm,
                "dims": [round(s / spec.voxel) for s in spec.size],
                "fiducials_mm": fids,
                "seconds": round(seconds, 3),
            }
        )
    else:
        print(
            f"wrote {len(files.slices)} CT slices to {files.ct_dir} ({seconds:.2f} s), "
            f"plan {files.plan}, fiducials {files.fiducials}"
        )
    return 0
