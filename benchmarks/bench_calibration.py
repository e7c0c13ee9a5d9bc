"""Pivot calibration and paired-point registration: dentnav vs scikit-surgery, same run (JSON).

Each case gives both libraries the same inputs (scikit-surgery in mm, as it expects; dentnav
in m) and checks that the answers agree before timing.  Times are the median over
``rounds`` interleaved rounds of the per-call mean over ``calls`` calls [µs];
``ratio = sksurgery_us / dentnav_us`` (> 1: dentnav faster).

Cases
-----
- ``pivot_algebraic_N``: :class:`navigation.calibration.pivot.AlgebraicPivot` (validates every pose,
  computes spread, condition, per-pose residuals, verdict) vs ``pivot_calibration`` (AOS).
- ``pivot_sphere``: :class:`~navigation.calibration.pivot.SpherePivot` vs ``sphere_fitting``.
- ``pivot_robust``: :class:`~navigation.calibration.pivot.RobustPivot` vs ``ransac`` (100 iterations,
  2 mm threshold), 10 % of the poses corrupted.
- ``registration``: :meth:`Registration.fit` (duplicate / collinearity / units checks,
  per-fiducial FRE) vs ``orthogonal_procrustes``; ``tre``: :func:`predict_tre` vs
  ``compute_tre_from_fle``; ``registration_and_tre``: both together.

Requires ``scikit-surgerycalibration`` and ``scikit-surgerycore`` (install with
``pip install --no-deps scikit-surgerycalibration scikit-surgerycore``).  BLAS threads are
pinned to 1 when run as a script, so that LAPACK calls are not skewed by thread contention.

Usage: ``python benchmarks/bench_calibration.py [--rounds 7] [--calls 200] [--seed 0]``
"""

from __future__ import annotations

import os

if __name__ == "__main__":  # before numpy is imported
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import argparse
import contextlib
import io
import json
import math
import random
import statistics
import time
from collections.abc import Callable
from importlib.metadata import version
from typing import Any

import numpy as np

from navigation.calibration.pivot import AlgebraicPivot, RobustPivot, SpherePivot
from navigation.calibration.registration import Registration, predict_tre
from navigation.sim.pivot import PivotSimulation
from planning import se3
from planning.errors import DeviceError

TARGET_RATIO = 5.0


def _peers() -> tuple[Any, Any, Any]:
    try:
        from sksurgerycalibration.algorithms import pivot as skpivot
        from sksurgerycore.algorithms import errors as skerrors
        from sksurgerycore.algorithms import procrustes as skprocrustes
    except ImportError as exc:
        raise DeviceError(
            f"{exc.name} is missing: pip install --no-deps scikit-surgerycalibration "
            "scikit-surgerycore"
        ) from None
    return skpivot, skprocrustes, skerrors


def _time(fns: dict[str, Callable[[], object]], rounds: int, calls: int) -> dict[str, float]:
    """Median over interleaved rounds of the mean time per call [µs]."""
    samples: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(calls):
                fn()
            samples[name].append((time.perf_counter() - t0) / calls * 1e6)
    return {k: statistics.median(v) for k, v in samples.items()}


def _case(
    ours: Callable[[], object], theirs: Callable[[], object], rounds: int, calls: int, **info: Any
) -> dict:
    t = _time({"dentnav": ours, "sksurgery": theirs}, rounds, calls)
    return {
        **info,
        "dentnav_us": round(t["dentnav"], 2),
        "sksurgery_us": round(t["sksurgery"], 2),
        "ratio": round(t["sksurgery"] / t["dentnav"], 2),
    }


def run_benchmark(
    n_poses: tuple[int, ...] = (100, 500), rounds: int = 7, calls: int = 200, seed: int = 0
) -> dict:
    """Run every case; returns the JSON-ready report (see the module docstring)."""
    skpivot, skprocrustes, skerrors = _peers()
    rng = np.random.default_rng(seed)
    sim = PivotSimulation(max_tilt=math.radians(40))
    cases: dict[str, dict] = {}
    quiet = contextlib.redirect_stdout(io.StringIO())  # sksurgery's RANSAC prints

    for n in n_poses:
        T = sim.poses(n, rng)
        Tmm = np.stack([se3.to_mm(Tk) for Tk in T])
        ours = AlgebraicPivot()
        a, (b_tip, b_post, _) = ours.solve(T), skpivot.pivot_calibration(Tmm)
        diff = max(
            np.abs(a.tip_offset * 1e3 - b_tip.ravel()).max(),
            np.abs(a.pivot_point * 1e3 - b_post.ravel()).max(),
        )
        cases[f"pivot_algebraic_{n}"] = _case(
            lambda ours=ours, T=T: ours.solve(T), lambda Tmm=Tmm: skpivot.pivot_calibration(Tmm),
            rounds, calls, poses=n, max_abs_diff_mm=float(diff),
        )  # fmt: skip

    n = n_poses[0]
    T = sim.poses(n, rng)
    Tmm = np.stack([se3.to_mm(Tk) for Tk in T])
    sphere, cfg_s = SpherePivot(), {"method": "sphere_fitting"}
    a, (b_tip, b_post, _) = sphere.solve(T), skpivot.pivot_calibration(Tmm, cfg_s)
    diff = max(
        np.abs(a.tip_offset * 1e3 - b_tip.ravel()).max(),
        np.abs(a.pivot_point * 1e3 - b_post.ravel()).max(),
    )
    cases["pivot_sphere"] = _case(
        lambda: sphere.solve(T), lambda: skpivot.pivot_calibration(Tmm, cfg_s),
        rounds, max(calls // 10, 1), poses=n, max_abs_diff_mm=float(diff),
    )  # fmt: skip

    bad = rng.choice(n, n // 10, replace=False)
    To = T.copy()
    To[bad, :3, 3] += rng.normal(size=(len(bad), 3)) * 0.01
    Tomm = np.stack([se3.to_mm(Tk) for Tk in To])
    robust = RobustPivot(threshold=2e-3)
    cfg_r = {"method": "ransac", "number_iterations": 100, "error_threshold": 2.0}
    random.seed(seed)
    with quiet:
        a, (b_tip, _, _) = robust.solve(To), skpivot.pivot_calibration(Tomm, cfg_r)
        cases["pivot_robust"] = _case(
            lambda: robust.solve(To), lambda: skpivot.pivot_calibration(Tomm, cfg_r),
            rounds, max(calls // 40, 1), poses=n, outliers=len(bad),
            max_abs_diff_mm=float(np.abs(a.tip_offset * 1e3 - b_tip.ravel()).max()),
        )  # fmt: skip

    ct = np.array(
        [[0.030, 0.020, 0.010], [-0.028, 0.022, 0.012], [0.002, -0.025, 0.018], [0.0, 0.03, -0.01]]
    )
    T_ct_patient = se3.random_transform(rng, max_translation=0.2)
    pat = se3.apply(se3.invert(T_ct_patient), ct) + rng.normal(scale=0.1e-3, size=ct.shape)
    ct_mm, pat_mm = ct * 1e3, pat * 1e3
    target = np.array([0.012, 0.004, -0.005])
    target_mm = target[None] * 1e3
    fle, fle2_mm = 0.25e-3, 0.25**2
    reg = Registration.fit(ct, pat)
    R, t, fre = skprocrustes.orthogonal_procrustes(ct_mm, pat_mm)
    diff = max(
        np.abs(reg.T_ct_patient[:3, :3] - R).max(),
        np.abs(reg.T_ct_patient[:3, 3] * 1e3 - t.ravel()).max(),
    )
    cases["registration"] = _case(
        lambda: Registration.fit(ct, pat), lambda: skprocrustes.orthogonal_procrustes(ct_mm, pat_mm),
        rounds, calls, fiducials=len(ct), max_abs_diff=float(diff),
        fre_diff_mm=float(abs(reg.fre * 1e3 - fre)),
    )  # fmt: skip
    cases["tre"] = _case(
        lambda: predict_tre(ct, target, fle),
        lambda: skerrors.compute_tre_from_fle(ct_mm, fle2_mm, target_mm),
        rounds, calls, fiducials=len(ct),
        note="values differ off axis-aligned centred configurations; see test_crosscheck_sksurgery",
    )  # fmt: skip

    def ours_both() -> float:
        return Registration.fit(ct, pat).predicted_tre(target, fle)

    def theirs_both() -> float:
        skprocrustes.orthogonal_procrustes(ct_mm, pat_mm)
        return skerrors.compute_tre_from_fle(ct_mm, fle2_mm, target_mm)

    cases["registration_and_tre"] = _case(ours_both, theirs_both, rounds, calls, fiducials=len(ct))
    return {
        "benchmark": "calibration",
        "unit": "µs per call (median of rounds)",
        "target_ratio": TARGET_RATIO,
        "cases": cases,
        "meets_target": {k: v["ratio"] >= TARGET_RATIO for k, v in cases.items()},
        "versions": {
            p: version(p) for p in ("numpy", "scikit-surgerycalibration", "scikit-surgerycore")
        },
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS", "default"),
        "rounds": rounds,
        "calls": calls,
        "seed": seed,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--calls", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(json.dumps(run_benchmark(rounds=args.rounds, calls=args.calls, seed=args.seed), indent=2))


if __name__ == "__main__":
    main()
