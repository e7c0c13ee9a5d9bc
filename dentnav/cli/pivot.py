"""``dentnav pivot FILE``: tool-tip (pivot) calibration from recorded marker poses (paper eq. 3).

FILE: whitespace text of stacked 4×4 rows (4 lines per pose), a directory of such files
(scikit-surgery's layout) or a ``.npy`` of shape (N, 4, 4); translations in ``--units``
(default mm).

``--json`` keys: ``method``, ``poses`` (count), ``inliers`` (count), ``tip_offset_mm``
(tip in the marker frame), ``pivot_point_mm`` (in the camera frame), ``rms_mm`` (RMS over
the inlier poses of ‖R_k b_tip + p_k − b_post‖), ``max_residual_mm``,
``rotation_spread_deg`` (largest angle of a pose from the mean rotation), ``condition``,
``verdict`` (good / marginal / poor).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from dentnav.cli._io import emit_json
from navigation.calibration.pivot import METHODS, calibrate_pivot
from navigation.calibration.pose_stack import load_poses


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="poses: 4×4 text rows, a directory or .npy")
    parser.add_argument("--method", choices=sorted(METHODS), default="algebraic")
    parser.add_argument(
        "--units", choices=("mm", "m"), default="mm", help="units of the stored translations"
    )
    parser.add_argument(
        "--min-spread-deg",
        type=float,
        default=15.0,
        metavar="DEG",
        help="refuse below this rotation spread (default 15°)",
    )
    parser.add_argument(
        "--threshold-mm",
        type=float,
        default=2.0,
        metavar="MM",
        help="robust method: inlier residual threshold (default 2 mm)",
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    poses = load_poses(args.file, units=args.units)
    options: dict[str, float] = {"min_spread": math.radians(args.min_spread_deg)}
    if args.method == "robust":
        options["threshold"] = args.threshold_mm / 1000.0
    res = calibrate_pivot(poses, args.method, **options)
    out = {
        "method": res.method,
        "poses": res.n_poses,
        "inliers": res.n_inliers,
        "tip_offset_mm": res.tip_offset * 1000.0,
        "pivot_point_mm": res.pivot_point * 1000.0,
        "rms_mm": res.rms * 1000.0,
        "max_residual_mm": float(np.max(res.residuals[res.inliers])) * 1000.0,
        "rotation_spread_deg": math.degrees(res.rotation_spread),
        "condition": res.condition,
        "verdict": res.verdict.value,
    }
    if args.json:
        emit_json(out)
    else:
        t, p = out["tip_offset_mm"], out["pivot_point_mm"]
        print(
            f"pivot calibration ({res.method}, {res.n_inliers}/{res.n_poses} poses): {res.verdict.value}"
        )
        print(f"  tip offset  [mm]: {t[0]:9.3f} {t[1]:9.3f} {t[2]:9.3f}  (marker frame)")
        print(f"  pivot point [mm]: {p[0]:9.3f} {p[1]:9.3f} {p[2]:9.3f}  (camera frame)")
        print(
            f"  RMS {out['rms_mm']:.3f} mm, max {out['max_residual_mm']:.3f} mm, "
            f"rotation spread {out['rotation_spread_deg']:.1f}°, condition {res.condition:.3g}"
        )
    return 0
