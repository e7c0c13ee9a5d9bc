"""``dentnav track --rig RIG.yaml --left L.png --right R.png [--markers FILE...] --json``.

Identifies the markers in one recorded stereo pair: blobs, epipolar matching and
triangulation, geometric identification, pose by SVD (see :mod:`navigation.tracking.tracker`).
Without ``--markers`` the default T, L and Seven are searched.  The rig file is OpenCV
FileStorage YAML (``K1 D1 K2 D2 R T image_size``, ``T`` in mm).

``--json`` prints exactly one object::

    {"markers": [{"name", "status", "T_cam_marker" (4×4, translation in mm, null
                  without a pose), "rms_mm", "leds_used"}, ...],
     "points_mm": [[x, y, z], ...], "timestamp": t}

A pair without any marker is a normal result (every status ``missing``).  Refused: the
same file (or a pixel-identical image) as ``--left`` and ``--right``, a negative or
non-finite ``--timestamp``, two marker files with the same name.
"""

from __future__ import annotations

import argparse
import math
import os

from dentnav.cli._io import emit_json


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rig", required=True, metavar="RIG.yaml", help="stereo rig file")
    parser.add_argument("--left", required=True, metavar="L.png", help="left image")
    parser.add_argument("--right", required=True, metavar="R.png", help="right image")
    parser.add_argument(
        "--markers", nargs="+", metavar="FILE", help="marker JSON files (default T, L, Seven)"
    )
    parser.add_argument("--timestamp", type=float, default=0.0, help="frame time [s]")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def _same_file(a: str, b: str) -> bool:
    """True when ``a`` and ``b`` name the same existing file."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from navigation.markers.geometry import default_markers, load_marker
    from navigation.tracking.tracker import Tracker
    from navigation.vision.frames import StereoFrame, read_gray
    from navigation.vision.rig_io import load_rig
    from planning.errors import InputError, ShapeError
    from planning.se3 import to_mm

    if not (math.isfinite(args.timestamp) and args.timestamp >= 0.0):
        raise InputError(
            field="--timestamp", value=args.timestamp, expected="a finite frame time ≥ 0 s"
        )
    if _same_file(args.left, args.right):
        raise InputError(
            field="--right",
            value=args.right,
            expected="the right camera's image, not the --left image again",
        )
    if os.path.isdir(args.rig):
        raise InputError(field="--rig", value=args.rig, expected="a rig YAML file, not a directory")
    rig = load_rig(args.rig)
    markers = [load_marker(f) for f in args.markers] if args.markers else default_markers()
    names = [m.name for m in markers]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(
            field="--markers", value=f"marker name {dup[0]!r} given twice", expected="unique names"
        )
    left = read_gray(args.left, field="--left")
    right = read_gray(args.right, field="--right")
    if left.shape == right.shape and left.max() > left.min() and np.array_equal(left, right):
        raise InputError(
            "it is pixel for pixel the --left image; a stereo pair is never identical",
            field="--right",
            value=args.right,
            expected="the right camera's image",
        )
    if left.shape != right.shape:
        raise ShapeError(
            field="right",
            value=f"shape {right.shape}",
            expected=f"the left image's shape {left.shape}",
        )
    frame = StereoFrame(left=left, right=right, timestamp=args.timestamp)
    result = Tracker(rig, markers).process(frame)
    out = {
        "markers": [
            {
                "name": name,
                "status": mp.status.value,
                "T_cam_marker": None if mp.T_cam_marker is None else to_mm(mp.T_cam_marker),
                "rms_mm": None if not np.isfinite(mp.rms) else mp.rms * 1000.0,
                "leds_used": list(mp.leds_used),
            }
            for name, mp in result.markers.items()
        ],
        "points_mm": result.points.points * 1000.0,
        "timestamp": result.timestamp,
    }
    if args.json:
        emit_json(out)
        return 0
    print(f"{result.points.count} points triangulated")
    for m in out["markers"]:
        line = f"  {m['name']:<10} {m['status']:<9}"
        if m["T_cam_marker"] is not None:
            t = np.asarray(m["T_cam_marker"])[:3, 3]
            line += (
                f" at ({t[0]:.1f}, {t[1]:.1f}, {t[2]:.1f}) mm, RMS {m['rms_mm']:.3f} mm,"
                f" LEDs {m['leds_used']}"
            )
        print(line)
    return 0
