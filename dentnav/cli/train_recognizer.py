"""``dentnav train recognizer``: train the neural marker recognizer and write its weights file.

Deterministic on CPU for a given ``--seed`` and ``--threads`` (see
:mod:`navigation.neural.train`); a tqdm progress bar goes to stderr.  The default budget
(``--epochs 24``) takes a few minutes on 2 cores and made the shipped
``navigation/neural/weights/recognizer.pt``.  Custom markers (JSON files, see
:mod:`navigation.markers.geometry`) are trained as extra classes after T, L and Seven (their
names must differ from those).  The flags are checked before any training; a model whose
held-out class accuracy on full markers is below 0.9 is still written, with a warning on
stderr (a 1–2 epoch run gives 0.0).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from dentnav.cli._io import emit_json

#: Below this held-out class accuracy (full markers) the model is reported as unusable.
MIN_ACCURACY = 0.9
MAX_EPOCHS, MAX_SAMPLES, MAX_THREADS, MAX_SEED = 10_000, 10_000_000, 256, 2**32 - 1


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, help="weights file to write (.pt)")
    parser.add_argument("--epochs", type=int, default=24, help="epochs (default 24)")
    parser.add_argument("--seed", type=int, default=0, help="seed of data and weights (default 0)")
    parser.add_argument(
        "--samples", type=int, default=None, metavar="N", help="random poses per epoch"
    )
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    parser.add_argument(
        "--markers", nargs="*", type=Path, default=(), metavar="FILE", help="custom marker JSON"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the training summary as JSON")


def run(args: argparse.Namespace) -> int:
    from navigation.markers.geometry import default_markers, load_marker
    from navigation.neural.modelfile import save_weights
    from navigation.neural.train import TrainConfig, train_recognizer
    from navigation.vision.camera import bumblebee2
    from planning.errors import FileAccessError, InputError

    for flag, value, lo, hi in (
        ("--epochs", args.epochs, 1, MAX_EPOCHS),
        ("--samples", args.samples, 1, MAX_SAMPLES),
        ("--threads", args.threads, 1, MAX_THREADS),
        ("--seed", args.seed, 0, MAX_SEED),
    ):
        if value is not None and not lo <= value <= hi:
            raise InputError(field=flag, value=value, expected=f"an integer {lo}–{hi}")
    parent = args.out.parent if str(args.out.parent) else Path(".")
    if args.out.is_dir():
        raise FileAccessError(
            field="--out", value=str(args.out), expected="a file path, not a directory"
        )
    if not parent.is_dir():  # before minutes of training, not after
        raise FileAccessError(
            field="--out", value=str(args.out), expected="a path in an existing directory"
        )
    if not os.access(parent, os.W_OK):
        raise FileAccessError(field="--out", value=str(args.out), expected="a writable directory")
    markers = default_markers() + [load_marker(p) for p in args.markers]
    names = [m.name for m in markers]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(
            "T, L and Seven are always trained",
            field="--markers",
            value=f"marker name {dup[0]!r} given twice",
            expected="names unique among themselves and the defaults",
        )
    kw = {"epochs": args.epochs, "seed": args.seed, "threads": args.threads}
    if args.samples is not None:
        kw["samples_per_epoch"] = args.samples
    config = TrainConfig(**kw)
    result = train_recognizer(markers, bumblebee2().left, config, progress=not args.quiet)
    path = save_weights(args.out, result.model, markers, result.metadata)
    val = result.metadata["validation"]
    summary = {
        "out": str(path),
        "markers": [m.name for m in markers],
        "epochs": config.epochs,
        "seed": config.seed,
        "parameters": result.metadata["parameters"],
        "train_seconds": result.metadata["train_seconds"],
        "validation": val,
    }
    accuracy = float(val["full_markers"]["class_accuracy"])
    if not accuracy >= MIN_ACCURACY:
        print(
            f"dentnav: warning: held-out class accuracy {accuracy:.3f} (full markers) is below "
            f"{MIN_ACCURACY:g}: {path} will mis-recognise markers; train longer (--epochs, "
            f"default 24) or with more --samples",
            file=sys.stderr,
        )
    if args.json:
        emit_json(summary)
    else:
        one = val["one_led_hidden"]
        print(
            f"wrote {path}: {summary['parameters']} parameters, "
            f"{summary['train_seconds']:.0f} s; held-out class accuracy: full markers "
            f"{val['full_markers']['class_accuracy']:.4f}, one LED hidden "
            f"{one['class_accuracy']:.4f}; stray clusters unknown "
            f"{val['stray_clusters_4plus']['unknown_recall']:.4f}"
        )
    return 0
