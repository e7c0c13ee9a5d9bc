"""Figures of the network alone on labelled samples (training report, tests).

:func:`evaluate_samples` runs the network (:func:`navigation.neural.candidates.run_model`) on
:class:`~navigation.neural.dataset.Samples` and scores its class, LED-label and coarse rotation
outputs against the ground truth — no geometric check (that is :mod:`navigation.sim.bench_recognizer`).
Angles in degrees.
"""

from __future__ import annotations

import numpy as np

from navigation.neural.candidates import run_model
from planning.se3 import Array


def _angles_deg(R_true: Array, R_est: Array) -> Array:
    rel = np.einsum("mji,mjk->mik", R_true, R_est)
    return np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))


def _mean(x: Array) -> float:
    return float(np.mean(x)) if np.size(x) else float("nan")


def _pct(x: Array, q: float) -> float:
    return float(np.percentile(x, q)) if np.size(x) else float("nan")


def evaluate_samples(model, samples, n_markers: int) -> dict:
    """Figures of ``model`` on labelled samples (:class:`~navigation.neural.dataset.Samples`):
    class accuracy (marker clusters), unknown recall (unknown clusters), LED-label (slot)
    accuracy, and on correctly classified marker clusters the raw rotation error [deg]
    (median, p95), the error modulo the planar flip and how often the flip head is right."""
    from navigation.neural.npnet import FLIP

    arrays = run_model(model, samples.q, samples.mask)
    pred = np.argmax(arrays.class_prob, 1)
    cls = samples.cls
    known = cls < n_markers
    slot_pred = np.argmax(arrays.slot_logp, -1)
    valid = samples.mask & known[:, None]
    ang = _angles_deg(samples.R_view_marker, arrays.R_view_marker)
    d = np.asarray(FLIP)
    ang2 = _angles_deg(samples.R_view_marker, arrays.R_view_marker * d[:, None] * d[None, :])
    ok = known & (pred == cls)
    return {
        "class_accuracy": _mean(pred[known] == cls[known]),
        "unknown_recall": _mean(pred[~known] == n_markers),
        "slot_accuracy": _mean(slot_pred[valid] == samples.slot[valid]),
        "rotation_error_deg_median": _pct(ang[ok], 50),
        "rotation_error_deg_p95": _pct(ang[ok], 95),
        "rotation_error_modulo_flip_deg_median": _pct(np.minimum(ang, ang2)[ok], 50),
        "flip_accuracy": _mean(ang[ok] <= ang2[ok]),
        "samples": len(cls),
    }
