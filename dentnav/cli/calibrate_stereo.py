"""``dentnav calibrate stereo``: calibrate the stereo rig from chessboard image pairs.

    dentnav calibrate stereo --images DIR --board 9x6 --square 20 --out rig.yaml [--json]

``DIR`` holds ``left_NNN.png`` / ``right_NNN.png`` pairs (or photographs named
``leftNN.jpg`` / ``rightNN.jpg``, as OpenCV's samples are); ``--board`` counts *inner*
corners; ``--square`` is the square side in mm.  ``--out`` is checked before any image
is read; the rig YAML that ``dentnav track --rig`` reads is written atomically, and
the RMS reprojection error printed.
JSON keys: ``out``, ``rms_px``, ``rms_left_px``, ``rms_right_px``, ``verdict``,
``pairs_used``, ``pairs_rejected``, ``per_view_errors_px``, ``baseline_mm``,
``T_mm``, ``focal_px`` (``{"left": [fx, fy], "right": [fx, fy]}``), ``image_size``.
"""

from __future__ import annotations

import argparse
import os
import re
from pathlib import Path

import numpy as np

from dentnav.cli._io import emit_json
from planning.errors import FileAccessError, InputError

_BOARD_RE = re.compile(r"^\s*(\d+)\s*[xX×]\s*(\d+)\s*$")


def parse_board(text: str) -> tuple[int, int]:
    """``"9x6"`` → ``(9, 6)`` inner corners."""
    m = _BOARD_RE.match(text)
    if not m:
        raise InputError(field="--board", value=text, expected="COLSxROWS inner corners, e.g. 9x6")
    return int(m.group(1)), int(m.group(2))


def check_out(text: str) -> Path:
    """The ``--out`` file path, refused unless its directory exists and is writable."""
    out = Path(text)
    parent = out.parent if str(out.parent) else Path(".")
    if out.is_dir():
        raise FileAccessError(field="--out", value=text, expected="a file path, not a directory")
    if not parent.is_dir():
        raise FileAccessError(field="--out", value=text, expected="a path in an existing directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise FileAccessError(field="--out", value=text, expected="a path in a writable directory")
    return out


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--images", required=True, metavar="DIR", help="left_NNN.png/right_NNN.png (or leftNN.jpg)"
    )
    parser.add_argument(
        "--board", required=True, metavar="COLSxROWS", help="inner corners, e.g. 9x6"
    )
    parser.add_argument(
        "--square", required=True, type=float, metavar="MM", help="square side [mm]"
    )
    parser.add_argument("--out", required=True, metavar="RIG.yaml", help="rig file to write")
    parser.add_argument(
        "--min-pairs", type=int, default=8, metavar="N", help="fewest usable pairs (default 8)"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    from navigation.vision.rig_io import save_rig
    from navigation.vision.stereo_calib import Chessboard, calibrate_stereo_dir

    cols, rows = parse_board(args.board)
    if not (np.isfinite(args.square) and args.square > 0):
        raise InputError(field="--square", value=args.square, expected="a positive side in mm")
    board = Chessboard(cols=cols, rows=rows, square=args.square / 1000.0)
    check_out(args.out)
    result = calibrate_stereo_dir(args.images, board, min_pairs=args.min_pairs)
    path = save_rig(result.rig, args.out, rms_px=result.rms_px)
    rig = result.rig
    summary = {
        "out": str(path),
        "rms_px": result.rms_px,
        "rms_left_px": result.rms_left_px,
        "rms_right_px": result.rms_right_px,
        "verdict": result.verdict,
        "pairs_used": list(result.pairs_used),
        "pairs_rejected": list(result.pairs_rejected),
        "per_view_errors_px": result.per_view_errors_px,
        "baseline_mm": rig.baseline * 1000.0,
        "T_mm": rig.T * 1000.0,
        "focal_px": {"left": [rig.left.fx, rig.left.fy], "right": [rig.right.fx, rig.right.fy]},
        "image_size": list(rig.left.image_size),
    }
    if args.json:
        emit_json(summary)
    else:
        print(
            f"RMS reprojection error: {result.rms_px:.3f} px ({result.verdict}; "
            f"left {result.rms_left_px:.3f} px, right {result.rms_right_px:.3f} px)"
        )
        print(
            f"pairs used: {len(result.pairs_used)}"
            + (
                f", rejected (board not found): {', '.join(result.pairs_rejected)}"
                if result.pairs_rejected
                else ""
            )
        )
        print(
            f"baseline {summary['baseline_mm']:.3f} mm; f = {rig.left.fx:.2f} / {rig.right.fx:.2f} px"
        )
        print(f"wrote {path}")
    return 0
