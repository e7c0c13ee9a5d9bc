"""The rotation-invariant recognizer network (paper III.B.2.b), in torch.

Input: one cluster of ≤ ``MAX_POINTS`` view-plane points ``q`` (B, P, 2) with a mask (B, P)
(:mod:`navigation.neural.features`).  Output, per cluster:

- ``class_logits`` (B, C + 1): the marker, or "unknown" (last) for a cluster no marker explains;
- ``slot_logits`` (B, P, S + 1): for each point, which LED of which marker it is (S global LED
  slots) or a stray (last) — the correspondences PnP and SVD need;
- ``R_view_marker`` (B, 3, 3): a coarse rotation of the marker in the view frame.

**Invariance by construction.**  The points are centred and scaled by their RMS radius; every
quantity the trunk sees is rotation-invariant: for each ordered pair (i, j) the distance
``|q_i − q_j|``, the dot product ``q_i·q_j``, the cross product ``q_i × q_j`` (signed: a planar
marker seen from the front is never mirrored, so handedness is information, not noise) and the
radii ``|q_i|``, ``|q_j|``.  The trunk is a message-passing network over the complete graph of
the cluster with masked mean+max aggregation (a DeepSets / PointNet-style set network), so the
outputs are also independent of the point order.  Class and slot outputs are therefore exactly
invariant to any in-image rotation of the cluster.  The rotation head is exactly *equivariant*:
the x-y parts of the two predicted rotation columns (6-D representation, Zhou et al. 2019) are
``Σ_i α_i q_i + β_i J q_i`` with invariant weights ``α_i, β_i`` (``J`` = 90° rotation), their z
parts invariant scalars; Gram–Schmidt then gives ``R(Rz(θ) q) = Rz(θ) R(q)``.  We chose this over
canonicalising the point set (PCA axes, farthest point) because canonical frames are undefined —
and flip under noise — for the near-symmetric subsets a 20 mm grid pattern shows when LEDs are
hidden; the invariant features need no such choice and the tests check the property exactly.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import NamedTuple

from navigation.neural._torch import require_torch
from navigation.neural.features import MAX_POINTS

# The constants live in the torch-free numpy twin of this network (one definition for both):
# N_EDGE pair features, N_GLOBAL global features, WHITEN_EPS whitening regularisation (relative
# to the trace), LOG_SCALE_REF typical log RMS radius of a cluster on the view plane, FLIP.
from navigation.neural.npnet import FLIP as FLIP
from navigation.neural.npnet import LOG_SCALE_REF as LOG_SCALE_REF
from navigation.neural.npnet import N_EDGE as N_EDGE
from navigation.neural.npnet import N_GLOBAL as N_GLOBAL
from navigation.neural.npnet import WHITEN_EPS as WHITEN_EPS

torch = require_torch()
nn = torch.nn
F = torch.nn.functional


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of :class:`RecognizerNet`; stored in the weights file."""

    n_markers: int
    n_slots: int
    hidden: int = 64
    layers: int = 3

    def to_dict(self) -> dict:
        return asdict(self)


class NetOutput(NamedTuple):
    class_logits: torch.Tensor  #: (B, C + 1)
    slot_logits: torch.Tensor  #: (B, P, S + 1)
    R_view_marker: torch.Tensor  #: (B, 3, 3) one of the two flip-related rotations
    flip_logit: torch.Tensor  #: (B,) > 0: the true rotation is ``flip(R_view_marker)``


def flip(R: torch.Tensor) -> torch.Tensor:
    """``D R D`` with ``D = diag(1, 1, −1)``: the other rotation with the same weak-perspective
    image (the planar pose ambiguity; the marker tilted the other way about the line of
    sight).  Commutes with rotations about the view axis, so it keeps the head equivariant."""
    d = torch.tensor(FLIP, dtype=R.dtype, device=R.device)
    return R * d[:, None] * d[None, :]


def _pair_features(qn: torch.Tensor) -> list[torch.Tensor]:
    """Distance, dot and cross product of every ordered pair, radii of both points."""
    P = qn.shape[1]
    qi = qn[:, :, None, :]
    qj = qn[:, None, :, :]
    dist = torch.sqrt(((qi - qj) ** 2).sum(-1) + 1e-12)
    dot = (qi * qj).sum(-1)
    cross = qi[..., 0] * qj[..., 1] - qi[..., 1] * qj[..., 0]
    r = torch.sqrt((qn**2).sum(-1) + 1e-12)
    return [dist, dot, cross, r[:, :, None].expand(-1, -1, P), r[:, None, :].expand(-1, P, -1)]


def invariant_inputs(q: torch.Tensor, mask: torch.Tensor):
    """Centred, scaled points ``qn`` (B, P, 2), pair features (B, P, P, N_EDGE), the pair mask
    (B, P, P) and the global features (B, 3): log scale, point count, log anisotropy.

    Pair features come from two versions of the point set: ``qn`` (centred, divided by the RMS
    radius) and its *whitened* form ``Σ^(−1/2) (q − c)``.  Under weak perspective a planar
    marker's image is an affine image of its LEDs (det > 0 when it faces the camera); whitening
    removes that affine distortion up to a rotation, so every view of a given LED subset whitens
    to one shape, only rotated — which the rotation-invariant features ignore.  Whitening is
    rotation-equivariant (``Σ → R Σ Rᵀ``), so invariance is kept exactly.
    """
    m = mask.to(q.dtype)
    n = m.sum(1, keepdim=True).clamp(min=1.0)
    centre = (q * m[..., None]).sum(1, keepdim=True) / n[..., None]
    qc = (q - centre) * m[..., None]
    cov = torch.einsum("bpi,bpj->bij", qc, qc) / n[:, :, None]
    tr = (cov[:, 0, 0] + cov[:, 1, 1]).clamp(min=1e-18)
    scale = torch.sqrt(tr)
    qn = qc / scale[:, None, None]
    evals, evecs = torch.linalg.eigh(
        cov / tr[:, None, None] + WHITEN_EPS * torch.eye(2, dtype=q.dtype)
    )
    w = evecs @ torch.diag_embed(evals.rsqrt()) @ evecs.transpose(1, 2)
    qw = torch.einsum("bij,bpj->bpi", w, qn) * m[..., None] / 2**0.5
    P = q.shape[1]
    pair = mask[:, :, None] & mask[:, None, :]
    feats = _pair_features(qn)
    # distances in units of the mean nearest-neighbour distance (≈ the 20 mm grid pitch)
    other = pair & ~torch.eye(P, dtype=torch.bool, device=q.device)[None]
    has = mask & other.any(2)
    nn_d = feats[0].masked_fill(~other, 1e4).amin(2)
    nn_d = torch.where(has, nn_d, torch.zeros_like(nn_d))
    unit = (nn_d.sum(1) / has.sum(1).clamp(min=1)).clamp(min=1e-3)
    rel = feats[0] / unit[:, None, None]
    edge = torch.stack([*feats, rel, torch.log(rel + 0.05), *_pair_features(qw)], -1)
    aniso = torch.log(evals[:, 1] + WHITEN_EPS) - torch.log(evals[:, 0] + WHITEN_EPS)
    glob = torch.stack([torch.log(scale) - LOG_SCALE_REF, n[:, 0] / MAX_POINTS, aniso], -1)
    return qn, edge, pair, glob


def _aggregate(x: torch.Tensor, pair: torch.Tensor) -> torch.Tensor:
    """Masked mean and max over j of (B, P, P, H) → (B, P, 2H)."""
    pm = pair[..., None].to(x.dtype)
    cnt = pm.sum(2).clamp(min=1.0)
    mean = (x * pm).sum(2) / cnt
    mx = x.masked_fill(~pair[..., None], -1e4).amax(2)
    mx = torch.where(pair.any(2)[..., None], mx, torch.zeros_like(mx))
    return torch.cat([mean, mx], -1)


class _MessageLayer(nn.Module):
    """``h_i ← h_i + W [mean_j, max_j] m_ij``, ``m_ij = W₂ relu(A h_i + B h_j + E e_ij)``."""

    def __init__(self, hidden: int) -> None:
        super().__init__()
        self.a = nn.Linear(hidden, hidden)
        self.b = nn.Linear(hidden, hidden, bias=False)
        self.e = nn.Linear(N_EDGE, hidden, bias=False)
        self.m = nn.Linear(hidden, hidden)
        self.out = nn.Linear(2 * hidden, hidden)
        self.norm = nn.LayerNorm(hidden)

    def forward(self, h, edge, pair, node_mask):
        msg = F.relu(self.m(F.relu(self.a(h)[:, :, None] + self.b(h)[:, None, :] + self.e(edge))))
        h = h + self.out(_aggregate(msg, pair))
        return self.norm(h) * node_mask[..., None]


class RecognizerNet(nn.Module):
    """Set network: class, per-point LED slot and coarse rotation of one cluster."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        H = config.hidden
        self.edge0 = nn.Sequential(nn.Linear(N_EDGE, H), nn.ReLU(), nn.Linear(H, H), nn.ReLU())
        self.node0 = nn.Sequential(nn.Linear(2 * H, H), nn.LayerNorm(H))
        self.layers = nn.ModuleList(_MessageLayer(H) for _ in range(config.layers))
        self.glob = nn.Sequential(
            nn.Linear(2 * H + N_GLOBAL, H), nn.ReLU(), nn.Linear(H, H), nn.ReLU()
        )
        self.cls_head = nn.Linear(H, config.n_markers + 1)
        self.point = nn.Sequential(nn.Linear(2 * H, H), nn.ReLU())
        self.slot_head = nn.Linear(H, config.n_slots + 1)
        self.rot_w = nn.Linear(H, 4)  # α1, β1, α2, β2 per point
        self.rot_z = nn.Linear(H, 2)  # z parts of the two columns
        self.flip_head = nn.Linear(H, 1)

    def forward(self, q: torch.Tensor, mask: torch.Tensor) -> NetOutput:
        qn, edge, pair, glob = invariant_inputs(q, mask)
        node_mask = mask.to(q.dtype)
        h = self.node0(_aggregate(self.edge0(edge), pair)) * node_mask[..., None]
        for layer in self.layers:
            h = layer(h, edge, pair, node_mask)
        hm = h.masked_fill(~mask[..., None], -1e4).amax(1)
        mean = (h * node_mask[..., None]).sum(1) / node_mask.sum(1, keepdim=True).clamp(min=1.0)
        g = self.glob(torch.cat([mean, hm, glob], -1))
        pf = self.point(torch.cat([h, g[:, None].expand_as(h)], -1))
        slot_logits = self.slot_head(pf)
        w = self.rot_w(pf) * node_mask[..., None]  # (B, P, 4)
        Jq = torch.stack([-qn[..., 1], qn[..., 0]], -1)
        cols = []
        for k in range(2):
            xy = (w[..., 2 * k, None] * qn + w[..., 2 * k + 1, None] * Jq).sum(1)
            cols.append(torch.cat([xy, self.rot_z(g)[:, k : k + 1]], -1))
        R = gram_schmidt(cols[0], cols[1])
        return NetOutput(self.cls_head(g), slot_logits, R, self.flip_head(g)[:, 0])


def gram_schmidt(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (B, 3, 3) from the 6-D representation (two 3-vectors per row)."""
    x = F.normalize(a, dim=-1, eps=1e-9)
    y = F.normalize(b - (x * b).sum(-1, keepdim=True) * x, dim=-1, eps=1e-9)
    z = torch.cross(x, y, dim=-1)
    return torch.stack([x, y, z], -1)


def count_parameters(model: nn.Module) -> int:
    return int(sum(p.numel() for p in model.parameters()))
