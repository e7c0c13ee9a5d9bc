"""Recognizer network: numpy forward vs the torch reference on the same clusters (JSON).

The clusters one stereo frame sends through the network (one marker's 4–6 blobs, a drop-level
batch of 5–15 subsets) and a monocular search batch (~60 subsets) — held-out samples of the
shipped markers.  For each batch size: µs per call of
:func:`navigation.neural.candidates.run_model` with the torch module (the reference) and with
its numpy copy (:class:`navigation.neural.npnet.NumpyNet`), median of ``--repeat`` calls,
interleaved, one thread for torch and BLAS; ``speedup`` = torch / numpy of the same run, and
the largest output difference (class probabilities, rotations).

Usage: ``python benchmarks/bench_recognizer_forward.py [--repeat 200] [--seed 5]``
"""

from __future__ import annotations

import os

if __name__ == "__main__":  # before numpy / torch are imported
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import argparse
import json
import time


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=200)
    ap.add_argument("--seed", type=int, default=5)
    args = ap.parse_args(argv)

    import numpy as np

    from navigation.markers.geometry import default_markers
    from navigation.neural._torch import require_torch
    from navigation.neural.dataset import marker_samples
    from navigation.neural.recognizer import NeuralRecognizer, run_model
    from navigation.vision.camera import bumblebee2

    require_torch().set_num_threads(1)
    rec = NeuralRecognizer.load()
    rng = np.random.default_rng(args.seed)
    s = marker_samples(default_markers(), bumblebee2().left, rng, 200, hidden=1, strays=1)
    out = {"repeat": args.repeat, "batches": {}}
    for B in (1, 2, 6, 15, 60):
        q, mask = s.q[:B], s.mask[:B]
        times: dict[str, list[float]] = {"torch": [], "numpy": []}
        nets = {"torch": rec.model, "numpy": rec.net}
        for k in range(args.repeat):
            for name in ("torch", "numpy") if k % 2 else ("numpy", "torch"):
                t0 = time.perf_counter()
                run_model(nets[name], q, mask)
                times[name].append(time.perf_counter() - t0)
        a, b = run_model(rec.model, q, mask), run_model(rec.net, q, mask)
        t_torch, t_numpy = (float(np.median(times[n])) * 1e6 for n in ("torch", "numpy"))
        out["batches"][str(B)] = {
            "torch_us": t_torch,
            "numpy_us": t_numpy,
            "speedup": t_torch / t_numpy,
            "max_class_prob_diff": float(np.abs(a.class_prob - b.class_prob).max()),
            "max_rotation_diff": float(np.abs(a.R_view_marker - b.R_view_marker).max()),
        }
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
