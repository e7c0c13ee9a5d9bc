"""The neural recognizer's answer for one cluster of blobs, and the network run that gives it.

:class:`Candidate` is one cluster's reading: marker class or "unknown", the network's coarse
rotation and its planar-flip alternative, and per blob which LED it is.  :func:`run_model`
evaluates the network (:mod:`navigation.neural.model`, or its numpy copy
:mod:`navigation.neural.npnet`) on padded clusters; :func:`assign_leds` turns the per-blob LED
probabilities into a one-to-one correspondence by an assignment (Hungarian,
:func:`scipy.optimize.linear_sum_assignment`): each LED at most once, any number of strays.
:class:`navigation.neural.recognizer.NeuralRecognizer` puts these together.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy.optimize import linear_sum_assignment

from navigation.neural._torch import require_torch
from navigation.neural.npnet import NumpyNet, predict
from planning.se3 import Array


class Candidate(NamedTuple):
    """One cluster's answer.

    ``name``: marker name, or ``None`` for unknown; ``class_index`` (``len(markers)`` = unknown);
    ``confidence``: softmax probability of the class; ``indices``: blob indices (into the array
    given to :meth:`~navigation.neural.recognizer.NeuralRecognizer.recognize`); ``leds``: the
    LED index of each of those blobs (−1 = stray); ``R_cam_marker``: the network's coarse
    rotation (3, 3) in the frame of the camera whose blobs were given; ``R_cam_marker_flip``: the
    planar-flip alternative (the same weak-perspective image, tilted the other way about the line
    of sight, see :func:`navigation.neural.model.flip`); ``flip_confidence``: the network's
    probability that ``R_cam_marker`` rather than the alternative is right; ``assignment``: mean
    probability of the chosen LED labels; ``class_prob`` (C + 1,) all class probabilities
    (unknown last) and ``slot_logp`` (n, S + 1) the per-blob LED log-probabilities, from which
    :meth:`~navigation.neural.recognizer.NeuralRecognizer.alternatives` decodes the other classes.
    """

    name: str | None
    class_index: int
    confidence: float
    indices: Array
    leds: Array
    R_cam_marker: Array
    R_cam_marker_flip: Array
    flip_confidence: float
    assignment: float
    class_prob: Array
    slot_logp: Array

    @property
    def is_marker(self) -> bool:
        return self.name is not None

    @property
    def n_leds(self) -> int:
        return int(np.count_nonzero(self.leds >= 0))


class NetArrays(NamedTuple):
    class_prob: Array  #: (M, C + 1)
    slot_logp: Array  #: (M, P, S + 1) log-probabilities
    R_view_marker: Array  #: (M, 3, 3) the network's rotation (flip head applied)
    flip_prob: Array  #: (M,) probability the network gives to ``R_view_marker`` vs its flip


def run_model(model, q: Array, mask: Array, batch: int = 2048) -> NetArrays:
    """Evaluate ``model`` on padded clusters (M, P, 2) without gradients → numpy arrays.

    ``model``: the torch :class:`~navigation.neural.model.RecognizerNet` (the reference) or its
    numpy copy :class:`~navigation.neural.npnet.NumpyNet` (the same function to float32
    rounding, ~3× faster on the small clusters of a frame; needs no torch).  With torch,
    clusters are processed in order of point count, each batch trimmed to its largest count
    (the network's cost grows with the square of the padded size); with numpy, each group of
    clusters of one size is computed unpadded (:func:`navigation.neural.npnet.predict`)."""
    if isinstance(model, NumpyNet):
        return NetArrays(*predict(model, q, mask, batch))
    torch = require_torch()
    from navigation.neural.model import FLIP

    M, P = mask.shape
    C, S = model.config.n_markers, model.config.n_slots
    probs = np.zeros((M, C + 1))
    slots = np.zeros((M, P, S + 1))
    rots = np.tile(np.eye(3), (M, 1, 1))
    conf = np.ones(M)
    counts = mask.sum(1)
    order = np.argsort(counts, kind="stable")
    with torch.inference_mode():
        for s in range(0, M, batch):
            idx = order[s : s + batch]
            n = max(int(counts[idx].max()), 1)
            out = model(
                torch.from_numpy(np.asarray(q[idx, :n], dtype=np.float32)),
                torch.from_numpy(np.asarray(mask[idx, :n], dtype=bool)),
            )
            probs[idx] = torch.softmax(out.class_logits, -1).double().numpy()
            slots[idx, :n] = torch.log_softmax(out.slot_logits, -1).double().numpy()
            R = out.R_view_marker.double().numpy()
            p_flip = torch.sigmoid(out.flip_logit).double().numpy()
            flipped = R * np.array(FLIP)[:, None] * np.array(FLIP)[None, :]
            rots[idx] = np.where((p_flip > 0.5)[:, None, None], flipped, R)
            conf[idx] = np.maximum(p_flip, 1.0 - p_flip)
    return NetArrays(probs, slots, rots, conf)


def assign_leds(slot_logp: Array, offset: int, n_leds: int) -> tuple[Array, float]:
    """One-to-one LED labels of ``n`` points from their slot log-probabilities (n, S + 1),
    restricted to one marker's slots ``offset … offset + n_leds − 1`` and the stray slot (last).
    Returns (labels (n,), −1 = stray; mean probability of the chosen labels)."""
    n = len(slot_logp)
    cols = np.concatenate([slot_logp[:, offset : offset + n_leds], slot_logp[:, -1:]], 1)
    cols = cols - np.logaddexp.reduce(cols, axis=1, keepdims=True)  # renormalise
    cost = np.concatenate([-cols[:, :n_leds], np.repeat(-cols[:, -1:], n, axis=1)], 1)
    rows, picks = linear_sum_assignment(cost)
    labels = np.full(n, -1)
    labels[rows] = np.where(picks < n_leds, picks, -1)
    chosen = np.exp(-cost[rows, picks])
    return labels, float(chosen.mean())


def slot_offsets(markers: Sequence) -> Array:
    """First global LED slot of each marker."""
    counts = [len(m.leds) for m in markers]
    return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(int)
