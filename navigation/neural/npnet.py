"""Inference-only forward of the recognizer network in numpy (no torch at run time).

:class:`~navigation.neural.model.RecognizerNet` is a small set network: one cluster of ~5
points costs ~60 tensor operations, and for such tiny tensors torch's per-operation dispatch
(~10 µs each on one CPU thread) is nearly all of the time of a forward pass (~1 ms).  This
module computes the *same function* with the same float32 weights in numpy, whose
per-operation overhead is ~1 µs (~0.25 ms a pass):

- the weights are read once from the torch module (:meth:`NumpyNet.from_module`) or from a
  state dict of arrays (:meth:`NumpyNet.from_state_dict`); nothing is retrained or rewritten;
- float32 throughout, like the torch model, except the 2 × 2 whitening ``Σ^(−1/2)``, solved in
  float64 (batched LAPACK ``eigh``) and rounded to float32;
- the edge projections of the first edge layer and of every message layer share one matmul
  (their weights concatenated), the heads on the same input share one, and clusters without
  padding skip the masking;
- a cluster's answer does not depend on the other clusters of the call, to the bit: clusters
  are computed at their own size (:func:`predict`) and the per-cluster products are stacks of
  one-row products (a BLAS ``gemv`` for one cluster would round differently from a ``gemm``
  for several), so the per-frame memo (:mod:`navigation.neural.framecache`) is exact.

The outputs agree with the torch forward to float32 rounding (≤ 2e-5 on logits and rotations,
checked by ``tests/navigation/neural/test_npnet.py``); the invariance arguments of
:mod:`navigation.neural.model` hold unchanged.  Only reading the ``.pt`` weights file (and
training) needs torch; this module imports nothing but numpy, so inference runs without torch
once the weights are loaded.  The torch module stays the reference
(:func:`navigation.neural.candidates.run_model` with the module, ``backend="torch"``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from navigation.neural.features import MAX_POINTS
from planning.errors import InputError
from planning.se3 import Array

#: Number of rotation-invariant pair features.
N_EDGE = 12
#: Number of global (per-cluster) invariant features.
N_GLOBAL = 3
#: Regularisation of the whitening (relative to the trace; collinear LEDs stay finite).
WHITEN_EPS = 0.02
#: Typical log RMS radius of a cluster on the view plane (markers at 0.3–0.8 m), for centring.
LOG_SCALE_REF = -3.2
#: The planar flip in the view frame: ``D = diag(1, 1, −1)`` (see ``model.flip``).
FLIP = (1.0, 1.0, -1.0)
#: LayerNorm epsilon of torch's default.
_LN_EPS = 1e-5

F32 = np.float32


class RawOutput(NamedTuple):
    """The network's raw outputs (float32): class logits (B, C + 1), slot logits
    (B, P, S + 1), rotation (B, 3, 3) and flip logit (B,)."""

    class_logits: Array
    slot_logits: Array
    R_view_marker: Array
    flip_logit: Array


_add = np.add.reduce
_max = np.maximum.reduce
_min = np.minimum.reduce
_ZERO = F32(0.0)
_WHITEN_I = WHITEN_EPS * np.eye(2)
_OFF: dict[int, Array] = {}


def _off_diagonal(P: int) -> Array:
    """``~eye(P)`` (memoised, read-only)."""
    if P not in _OFF:
        off = ~np.eye(P, dtype=bool)
        off.flags.writeable = False
        _OFF[P] = off
    return _OFF[P]


try:  # the gufunc behind np.linalg.eigh: its wrapper's checks cost more than a 2 × 2 solve
    from numpy.linalg import _umath_linalg

    _EIGH = getattr(_umath_linalg, "eigh_lo", None)
except ImportError:  # pragma: no cover - other numpy layouts
    _EIGH = None


def _eigh(A: Array) -> tuple[Array, Array]:
    """``np.linalg.eigh`` of a (B, 2, 2) float64 stack (ascending eigenvalues)."""
    if _EIGH is not None:
        return _EIGH(A, signature="d->dd")
    return np.linalg.eigh(A)  # pragma: no cover


def _relu(x: Array) -> Array:
    return np.maximum(x, _ZERO, out=x)


#: Storage order of the pair features here → their index in ``model.invariant_inputs``: the
#: five pair features of ``qn`` and of the whitened ``qw`` interleaved (computed in one pass on
#: both point sets), then the relative distance and its log.
FEATURE_ORDER = (0, 7, 1, 8, 2, 9, 3, 10, 4, 11, 5, 6)


def _pair_features(q2: Array, out: Array) -> None:
    """Distance, dot and cross product of every ordered pair of points ``q2`` (B, P, 2) and the
    radii of both points, written to ``out[0 … 4]`` (each (B, P, P))."""
    x, y = q2[..., 0], q2[..., 1]
    xi, xj, yi, yj = x[:, :, None], x[:, None, :], y[:, :, None], y[:, None, :]
    dx, dy = xi - xj, yi - yj
    np.sqrt(dx * dx + dy * dy + F32(1e-12), out=out[0])
    np.add(xi * xj, yi * yj, out=out[1])
    np.subtract(xi * yj, yi * xj, out=out[2])
    r = np.sqrt(x * x + y * y + F32(1e-12))
    out[3] = r[:, :, None]
    out[4] = r[:, None, :]


def invariant_inputs(q: Array, mask: Array, full: bool):
    """numpy twin of :func:`navigation.neural.model.invariant_inputs` (float32): ``qn``
    (B, P, 2), the pair features (N_EDGE, B, P, P) (feature axis first, in
    :data:`FEATURE_ORDER`), the pair mask (B, P, P) or ``None`` when ``full`` (no padding) and
    the global features (B, N_GLOBAL)."""
    B, P, _ = q.shape
    if full:
        n = F32(P)  # points per cluster
        qc = q - _add(q, axis=1, keepdims=True) / n
        cov = np.einsum("bpi,bpj->bij", qc, qc) / n
    else:
        m = mask.astype(F32)
        n = np.maximum(_add(m, axis=1), F32(1.0))  # (B,)
        qm = q * m[..., None]
        qc = (q - _add(qm, axis=1, keepdims=True) / n[:, None, None]) * m[..., None]
        cov = np.einsum("bpi,bpj->bij", qc, qc) / n[:, None, None]
    tr = np.maximum(cov[:, 0, 0] + cov[:, 1, 1], F32(1e-18))
    scale = np.sqrt(tr)
    qn = qc / scale[:, None, None]
    # whitening Σ^(−1/2) of the trace-normalised covariance, in float64 (2 × 2 eigh)
    evals, V = _eigh(cov.astype(np.float64) / tr[:, None, None] + _WHITEN_I)
    W = (V * (1.0 / np.sqrt(2.0 * evals))[:, None, :]) @ V.transpose(0, 2, 1)
    qw = qn @ W.astype(F32)  # W is symmetric: W q_p for every point
    if not full:
        qw = qw * m[..., None]
    feats = np.empty((N_EDGE, B, P, P), dtype=F32)  # in FEATURE_ORDER
    _pair_features(np.concatenate([qn, qw]), feats[:10].reshape(5, 2 * B, P, P))
    dist = feats[0]
    off = _off_diagonal(P)
    if full:
        pair = None
        nn_d = _min(np.where(off, dist, F32(1e4)), axis=2)
        if P < 2:
            nn_d = np.zeros_like(nn_d)
        cnt = F32(max(P if P > 1 else 0, 1))
    else:
        pair = mask[:, :, None] & mask[:, None, :]
        other = pair & off
        has = mask & other.any(2)
        nn_d = np.where(has, _min(np.where(other, dist, F32(1e4)), axis=2), _ZERO)
        cnt = np.maximum(has.sum(1), 1).astype(F32)
    unit = np.maximum(_add(nn_d, axis=1) / cnt, F32(1e-3))
    rel = np.divide(dist, unit[:, None, None], out=feats[10])
    np.log(rel + F32(0.05), out=feats[11])
    aniso = (np.log(evals[:, 1] + WHITEN_EPS) - np.log(evals[:, 0] + WHITEN_EPS)).astype(F32)
    glob = np.empty((B, N_GLOBAL), dtype=F32)
    glob[:, 0] = np.log(scale) - F32(LOG_SCALE_REF)
    glob[:, 1] = n / F32(MAX_POINTS)
    glob[:, 2] = aniso
    return qn, feats, pair, glob


def _aggregate(x: Array, pair: Array | None) -> Array:
    """Masked mean and max over j of (B, P, P, H) → (B, P, 2H); ``pair=None``: no padding."""
    if pair is None:
        P = x.shape[2]
        return np.concatenate([_add(x, axis=2) / F32(P), _max(x, axis=2)], -1)
    pm = pair[..., None].astype(F32)
    cnt = np.maximum(_add(pm, axis=2), F32(1.0))
    mean = _add(x * pm, axis=2) / cnt
    mx = _max(np.where(pair[..., None], x, F32(-1e4)), axis=2)
    mx = np.where(pair.any(2)[..., None], mx, _ZERO)
    return np.concatenate([mean, mx], -1)


def _layer_norm(x: Array, w: Array, b: Array) -> Array:
    """torch's LayerNorm over the last axis: ``(x − mean) / √(var + ε) · w + b`` (biased var)."""
    H = F32(x.shape[-1])
    xc = x - _add(x, axis=-1, keepdims=True) / H
    var = np.einsum("...i,...i->...", xc, xc)[..., None] / H
    xc /= np.sqrt(var + F32(_LN_EPS))
    xc *= w
    xc += b
    return xc


def _unit(v: Array) -> Array:
    return v / np.maximum(np.sqrt(_add(v * v, axis=-1, keepdims=True)), F32(1e-9))


def gram_schmidt(a: Array, b: Array) -> Array:
    """Rotations (B, 3, 3) from two 3-vectors (B, 3) per row (Zhou et al. 2019), as ``model``:
    columns ``x = â``, ``y`` = the unit part of ``b`` orthogonal to ``x``, ``z = x × y``."""
    R = np.empty((len(a), 3, 3), dtype=np.result_type(a, b))
    x = R[:, :, 0] = _unit(a)
    y = R[:, :, 1] = _unit(b - _add(x * b, axis=-1, keepdims=True) * x)
    x0, x1, x2 = x[:, 0], x[:, 1], x[:, 2]
    y0, y1, y2 = y[:, 0], y[:, 1], y[:, 2]
    R[:, 0, 2] = x1 * y2 - x2 * y1
    R[:, 1, 2] = x2 * y0 - x0 * y2
    R[:, 2, 2] = x0 * y1 - x1 * y0
    return R


class NumpyNet:
    """The recognizer network's forward pass in numpy, weights copied from the torch model.

    ``config`` is the model's :class:`~navigation.neural.model.ModelConfig` (any object with
    ``n_markers``, ``n_slots``, ``hidden``, ``layers``)."""

    def __init__(self, config: Any, weights: Mapping[str, Array]) -> None:
        self.config = config
        H, L = int(config.hidden), int(config.layers)
        need = ["edge0.0.weight", "cls_head.weight", f"layers.{L - 1}.norm.weight"]
        for key in need:
            if key not in weights:
                raise InputError(field="weights", value=f"no {key!r}", expected="a RecognizerNet")

        def w(name: str) -> Array:  # (in, out), float32, contiguous
            return np.ascontiguousarray(np.asarray(weights[f"{name}.weight"], dtype=F32).T)

        def b(name: str) -> Array:
            return np.asarray(weights[f"{name}.bias"], dtype=F32)

        def cat(*parts: Array) -> Array:
            return np.ascontiguousarray(np.concatenate(parts, -1))

        self.hidden, self.n_layers = H, L
        self.C, self.S = int(config.n_markers), int(config.n_slots)
        # one (N_EDGE, H (1 + L)) matmul: edge0's first layer and every layer's e(edge) (with
        # the bias of that layer's a(h) added here: a h_i + b h_j + e_ij is summed once)
        W_edge = cat(w("edge0.0"), *(w(f"layers.{k}.e") for k in range(L)))
        self.W_edge = np.ascontiguousarray(W_edge[list(FEATURE_ORDER)])
        self.b_edge = cat(b("edge0.0"), *(b(f"layers.{k}.a") for k in range(L)))
        self.e1 = (w("edge0.2"), b("edge0.2"))
        self.node0 = (w("node0.0"), b("node0.0"))
        self.node0_ln = (np.asarray(weights["node0.1.weight"], F32), b("node0.1"))
        self.layers = []
        for k in range(L):
            p = f"layers.{k}"
            self.layers.append(
                (
                    cat(w(f"{p}.a"), w(f"{p}.b")),  # h @ [A | B]
                    (w(f"{p}.m"), b(f"{p}.m")),
                    (w(f"{p}.out"), b(f"{p}.out")),
                    (np.asarray(weights[f"{p}.norm.weight"], F32), b(f"{p}.norm")),
                )
            )
        self.g0, self.g1 = (w("glob.0"), b("glob.0")), (w("glob.2"), b("glob.2"))
        Wp = w("point.0")  # (2H, H): [h | g] → split so that g is projected once per cluster
        self.point = (np.ascontiguousarray(Wp[:H]), np.ascontiguousarray(Wp[H:]), b("point.0"))
        # per-cluster heads on g: class, rotation z parts, flip; per-point heads: slot, rot_w
        self.g_heads = (
            cat(w("cls_head"), w("rot_z"), w("flip_head")),
            cat(b("cls_head"), b("rot_z"), b("flip_head")),
        )
        self.p_heads = (cat(w("slot_head"), w("rot_w")), cat(b("slot_head"), b("rot_w")))

    @classmethod
    def from_state_dict(cls, config: Any, state: Mapping[str, Any]) -> NumpyNet:
        """From a state dict of torch tensors or arrays (``RecognizerNet.state_dict()``)."""
        arrays = {}
        for k, v in state.items():
            if hasattr(v, "detach"):
                v = v.detach().cpu().numpy()
            arrays[k] = np.asarray(v, dtype=F32)
        return cls(config, arrays)

    @classmethod
    def from_module(cls, model: Any) -> NumpyNet:
        """A numpy copy of a :class:`~navigation.neural.model.RecognizerNet`'s weights."""
        return cls.from_state_dict(model.config, model.state_dict())

    def forward(self, q: Array, mask: Array) -> RawOutput:
        """Raw outputs of clusters ``q`` (B, P, 2) with validity ``mask`` (B, P) (float32)."""
        q = np.asarray(q, dtype=F32)
        mask = np.asarray(mask, dtype=bool)
        B, P, _ = q.shape
        full = bool(mask.all())
        H, C, S = self.hidden, self.C, self.S
        qn, feats, pair, glob = invariant_inputs(q, mask, full)
        node_mask = None if full else mask.astype(F32)[..., None]
        # every product is a stack of per-cluster products, (B, rows, ·) @ (·, ·): numpy runs one
        # small gemm per cluster, which a BLAS thread pool leaves on the calling thread — one
        # (B·rows, ·) product of a drop-level batch is large enough to wake the pool, which on
        # a shared 2-core machine costs milliseconds (measured) — and each cluster's answer
        # does not depend on the others
        E = np.ascontiguousarray(feats.reshape(N_EDGE, B, P * P).transpose(1, 2, 0))
        pre = E @ self.W_edge  # (B, P², H (1 + L))
        pre += self.b_edge
        x = _relu(pre[..., :H].copy())
        W, bias = self.e1
        x = _relu(np.add(x @ W, bias)).reshape(B, P, P, H)
        W, bias = self.node0
        h = _layer_norm(_aggregate(x, pair) @ W + bias, *self.node0_ln)
        if node_mask is not None:
            h *= node_mask
        for k, (Wab, (Wm, bm), (Wo, bo), ln) in enumerate(self.layers):
            ab = h @ Wab
            z = ab[:, :, None, :H] + ab[:, None, :, H:]
            z += pre[..., H * (k + 1) : H * (k + 2)].reshape(B, P, P, H)
            msg = _relu(np.add(_relu(z).reshape(B, P * P, H) @ Wm, bm)).reshape(B, P, P, H)
            h = _layer_norm(h + (_aggregate(msg, pair) @ Wo + bo), *ln)
            if node_mask is not None:
                h *= node_mask
        if node_mask is None:
            hm = _max(h, axis=1)
            mean = _add(h, axis=1) / F32(P)
        else:
            hm = _max(np.where(mask[..., None], h, F32(-1e4)), axis=1)
            mean = _add(h * node_mask, axis=1) / np.maximum(_add(node_mask, axis=1), F32(1.0))
        # cluster-level products as stacks of one-row products, (B, 1, ·) @ (·, ·): a (B, ·)
        # product would round differently for B = 1 (BLAS gemv) than for B > 1 (gemm)
        (W0, b0), (W1, b1) = self.g0, self.g1
        g = _relu(np.concatenate([mean, hm, glob], -1)[:, None, :] @ W0 + b0)
        g = _relu(g @ W1 + b1)  # (B, 1, H)
        Wh, Wg, bp = self.point
        pf = _relu(h @ Wh + (g @ Wg + bp))
        heads = pf @ self.p_heads[0] + self.p_heads[1]  # (B, P, S + 1 + 4)
        slot_logits, w = heads[..., : S + 1], heads[..., S + 1 :]
        if node_mask is not None:
            w = w * node_mask
        gh = (g @ self.g_heads[0] + self.g_heads[1])[:, 0]  # (B, C + 1 + 2 + 1)
        # columns Σ_p α_p q_p + β_p J q_p (J = 90° rotation), then their z parts
        qx, qy = qn[..., 0, None], qn[..., 1, None]
        alpha, beta = w[..., 0::2], w[..., 1::2]  # (B, P, 2): columns 1 and 2
        cx = _add(alpha * qx - beta * qy, axis=1)
        cy = _add(alpha * qy + beta * qx, axis=1)
        ab = np.empty((2, B, 3), dtype=F32)  # the two columns (x, y, z parts)
        ab[:, :, 0], ab[:, :, 1], ab[:, :, 2] = cx.T, cy.T, gh[:, C + 1 : C + 3].T
        return RawOutput(gh[:, : C + 1], slot_logits, gram_schmidt(ab[0], ab[1]), gh[:, C + 3])

    __call__ = forward


def softmax(x: Array) -> Array:
    e = np.exp(x - _max(x, axis=-1, keepdims=True))
    return e / _add(e, axis=-1, keepdims=True)


def log_softmax(x: Array) -> Array:
    s = x - _max(x, axis=-1, keepdims=True)
    return s - np.log(_add(np.exp(s), axis=-1, keepdims=True))


def sigmoid(x: Array) -> Array:
    return F32(1.0) / (F32(1.0) + np.exp(-x))


def predict(net: NumpyNet, q: Array, mask: Array, batch: int = 2048):
    """Post-processed outputs of padded clusters ``q`` (M, P, 2) / ``mask`` (M, P), as
    :func:`navigation.neural.candidates.run_model` returns them (float64): class
    probabilities (M, C + 1), slot log-probabilities (M, P, S + 1; zero beyond each cluster's
    points), rotations with the flip head applied (M, 3, 3), flip confidences (M,).

    Clusters are grouped by their extent (last valid point) and each group is computed trimmed
    to it (one forward pass per size), so a cluster is computed without padding and its answer
    does not depend on the other clusters of the call (float32 rounding included)."""
    mask = np.asarray(mask, dtype=bool)
    M, P = mask.shape
    C, S = int(net.config.n_markers), int(net.config.n_slots)
    probs = np.zeros((M, C + 1))
    slots = np.zeros((M, P, S + 1))
    rots = np.empty((M, 3, 3))
    rots[:] = np.eye(3)
    conf = np.ones(M)
    if M == 0:
        return probs, slots, rots, conf
    if mask.all():
        groups = [(P, np.arange(M))]
    else:
        extent = np.where(mask.any(1), P - np.argmax(mask[:, ::-1], axis=1), 0)
        groups = [(int(n), np.flatnonzero(extent == n)) for n in np.unique(extent)]
    d = np.asarray(FLIP)
    D2 = d[:, None] * d[None, :]
    for n, rows in groups:
        k = max(int(n), 1)
        for s in range(0, len(rows), batch):
            idx = rows[s : s + batch]
            out = net(np.asarray(q[idx, :k], dtype=F32), mask[idx, :k])
            probs[idx] = softmax(out.class_logits)
            slots[idx, :k] = log_softmax(out.slot_logits)
            R = out.R_view_marker.astype(np.float64)
            p_flip = sigmoid(out.flip_logit).astype(np.float64)
            rots[idx] = np.where((p_flip > 0.5)[:, None, None], R * D2, R)
            conf[idx] = np.maximum(p_flip, 1.0 - p_flip)
    return probs, slots, rots, conf
