"""``dentnav sample-data DIR``: simulated data to try ``track`` and ``calibrate stereo`` on.

    dentnav sample-data DIR [--pairs 12] [--seed 0] [--force] [--json]

Writes, from the simulated Bumblebee2-like rig (:func:`navigation.vision.camera.bumblebee2`)
and camera (:mod:`navigation.sim.camera`):

- ``DIR/rig.yaml``: the rig, as ``dentnav track --rig`` and OpenCV read it (``T`` in mm);
- ``DIR/left.png``, ``DIR/right.png``: one stereo frame with the default markers T, L and
  Seven in view (and a few stray reflections);
- ``DIR/truth.json``: the markers' true poses ``T_cam_marker`` (translation in mm);
- ``DIR/chessboard/left_NNN.png``, ``right_NNN.png``: ``--pairs`` views of a chessboard
  of 9×6 inner corners and 20 mm squares, all in both images;

then prints the commands that use them.  A non-empty ``DIR`` is refused unless ``--force``;
every file is written atomically.  ``--json`` keys: ``directory``, ``rig``, ``left``,
``right``, ``truth``, ``chessboard``, ``pairs``, ``board``, ``square_mm``, ``commands``.
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path
from typing import Any

import numpy as np

from dentnav.cli._io import emit_json, jsonable
from planning.errors import FileAccessError, InputError

#: The simulated chessboard: inner corners and square side [m].
BOARD_COLS, BOARD_ROWS, BOARD_SQUARE = 9, 6, 0.020
MAX_SEED = 2**32 - 1
MAX_PAIRS = 50


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("directory", metavar="DIR", help="output directory (created if missing)")
    parser.add_argument(
        "--pairs", type=int, default=12, metavar="N", help="chessboard pairs (default 12)"
    )
    parser.add_argument("--seed", type=int, default=0, help="simulation seed (default 0)")
    parser.add_argument("--force", action="store_true", help="write into a non-empty DIR")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _check_args(args: argparse.Namespace) -> Path:
    """The flags in their own names, and the output directory, before anything is drawn."""
    if not 8 <= args.pairs <= MAX_PAIRS:
        raise InputError(
            field="--pairs",
            value=args.pairs,
            expected=f"8 to {MAX_PAIRS} (calibrate stereo needs 8 by default)",
        )
    if not 0 <= args.seed <= MAX_SEED:
        raise InputError(field="--seed", value=args.seed, expected=f"an integer 0–{MAX_SEED}")
    out = Path(args.directory)
    if out.exists() and not out.is_dir():
        raise FileAccessError(field="DIR", value=str(out), expected="a directory")
    if out.is_dir() and any(out.iterdir()) and not args.force:
        raise FileAccessError(
            field="DIR", value=str(out), expected="a new or empty directory (or --force)"
        )
    try:
        (out / "chessboard").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FileAccessError(
            field="DIR", value=str(out), expected=f"a creatable directory ({exc.strerror})"
        ) from None
    return out


def _write_png(path: Path, image: np.ndarray) -> Path:
    import cv2

    from planning.atomic import atomic_write_bytes

    ok, data = cv2.imencode(".png", image)
    if not ok:  # pragma: no cover - an 8-bit grey image always encodes
        raise FileAccessError(field="path", value=str(path), expected="an encodable image")
    return atomic_write_bytes(path, data.tobytes())


def write_sample_data(out: Path, pairs: int, seed: int) -> dict[str, Any]:
    """Write the rig, the marker frame with its truth and the chessboard pairs into ``out``.

    Args:
        out: An existing, writable directory with a ``chessboard`` subdirectory.
        pairs: Number of chessboard pairs.
        seed: Seed of the scene, the board poses and the sensor noise.

    Returns:
        The paths written (``rig``, ``left``, ``right``, ``truth``, ``chessboard``).
    """
    from navigation.markers.geometry import default_markers
    from navigation.sim.bench_tracking import make_scenes, render
    from navigation.sim.camera import SimulatedStereoCamera, chessboard_poses
    from navigation.vision.camera import bumblebee2
    from navigation.vision.rig_io import save_rig
    from planning.atomic import atomic_write_json
    from planning.se3 import to_mm

    rig = bumblebee2()
    cam = SimulatedStereoCamera(rig, seed=seed)
    markers = default_markers()
    scene = make_scenes(rig, markers, 1, seed=seed)[0]
    frame = render(cam, markers, [scene], stray=3)[0]
    written = {
        "rig": save_rig(rig, out / "rig.yaml"),
        "left": _write_png(out / "left.png", frame.left),
        "right": _write_png(out / "right.png", frame.right),
        "truth": atomic_write_json(
            out / "truth.json",
            jsonable(
                {
                    "units": "mm",
                    "markers": [
                        {"name": m.name, "T_cam_marker": to_mm(T)} for m, T in zip(markers, scene)
                    ],
                }
            ),
        ),
        "chessboard": out / "chessboard",
    }
    for k, T in enumerate(
        chessboard_poses(rig, BOARD_COLS, BOARD_ROWS, BOARD_SQUARE, pairs, seed=seed)
    ):
        view = cam.render_chessboard(T, BOARD_COLS, BOARD_ROWS, BOARD_SQUARE)
        _write_png(out / "chessboard" / f"left_{k:03d}.png", view.left)
        _write_png(out / "chessboard" / f"right_{k:03d}.png", view.right)
    return written


def follow_up(written: dict[str, Any]) -> list[str]:
    """The commands a new user runs next on the sample data."""
    q = {k: shlex.quote(str(v)) for k, v in written.items()}
    calibrated = shlex.quote(str(Path(written["rig"]).with_name("rig_calibrated.yaml")))
    return [
        f"dentnav track --rig {q['rig']} --left {q['left']} --right {q['right']}",
        f"dentnav calibrate stereo --images {q['chessboard']} --board "
        f"{BOARD_COLS}x{BOARD_ROWS} --square {BOARD_SQUARE * 1000:g} --out {calibrated}",
        f"dentnav track --rig {calibrated} --left {q['left']} --right {q['right']}",
    ]


def run(args: argparse.Namespace) -> int:
    out = _check_args(args)
    written = write_sample_data(out, args.pairs, args.seed)
    commands = follow_up(written)
    if args.json:
        emit_json(
            {
                "directory": str(out),
                **{k: str(v) for k, v in written.items()},
                "pairs": args.pairs,
                "board": f"{BOARD_COLS}x{BOARD_ROWS}",
                "square_mm": BOARD_SQUARE * 1000.0,
                "commands": commands,
            }
        )
        return 0
    print(f"wrote {written['rig']} (the simulated rig)")
    print(f"wrote {written['left']}, {written['right']} (markers T, L, Seven in view)")
    print(f"wrote {written['truth']} (the markers' true poses, mm)")
    print(
        f"wrote {args.pairs} chessboard pairs in {written['chessboard']} "
        f"({BOARD_COLS}x{BOARD_ROWS} inner corners, {BOARD_SQUARE * 1000:g} mm squares)"
    )
    print("try:")
    for c in commands:
        print(f"  {c}")
    return 0
