"""Training of the recognizer on simulated clusters — deterministic on CPU, minutes on 2 cores.

Every epoch draws a fresh :func:`navigation.neural.dataset.training_set` (the Fig. 9 1° grid of
each marker plus random poses, stray clusters and fragments) from a seed derived from
``TrainConfig.seed`` and the epoch, so the model never sees the same noise twice and the run is
reproducible: ``torch.manual_seed``, ``torch.use_deterministic_algorithms(True)`` and a fixed
thread count make two runs with the same seed give bit-identical weights on the same machine.

Loss = cross-entropy of the class + cross-entropy of each point's LED slot + ``rot_weight`` ×
``‖R − R_true‖²_F`` (= 4 (1 − cos θ)) of the coarse rotation, on marker clusters only.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import numpy as np

from navigation.neural._torch import require_torch
from navigation.neural.dataset import (
    DatasetConfig,
    Samples,
    marker_samples,
    stray_samples,
    training_set,
)
from planning.errors import InputError


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of :func:`train_recognizer`."""

    epochs: int = 24
    samples_per_epoch: int = 24000  #: random marker poses per epoch (+ grid, strays, fragments)
    batch_size: int = 256
    lr: float = 3e-3
    weight_decay: float = 1e-4
    rot_weight: float = 1.0
    slot_weight: float = 1.0
    hidden: int = 64
    layers: int = 3
    seed: int = 0
    threads: int = 2
    grid: bool = True  #: include the Fig. 9 1°-step grid in every epoch
    validation_samples: int = 4000

    def __post_init__(self) -> None:
        for name in ("epochs", "samples_per_epoch", "batch_size", "hidden", "layers", "threads"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise InputError(field=name, value=v, expected="a positive integer")
        if not self.lr > 0:
            raise InputError(field="lr", value=self.lr, expected="a positive learning rate")


class TrainResult(NamedTuple):
    model: Any  #: the trained RecognizerNet (eval mode)
    history: list[dict]  #: per epoch: loss terms, seconds
    metadata: dict  #: what goes into the weights file


def to_tensors(samples: Samples, torch):
    """The network inputs and labels of ``samples`` as torch tensors."""
    R = samples.R_view_marker.astype(np.float32)
    return (
        torch.from_numpy(samples.q.astype(np.float32)),
        torch.from_numpy(samples.mask),
        torch.from_numpy(samples.cls.astype(np.int64)),
        torch.from_numpy(samples.slot.astype(np.int64)),
        torch.from_numpy(R),
    )


def _batches(counts: np.ndarray, batch_size: int, gen, torch) -> list:
    """Mini-batches of sample indices of equal point count (so padding can be trimmed to the
    count, which makes the pair tensors ~4× smaller), in a random order; ``(index, n)`` pairs.
    Points are compacted to the front by the data generator."""
    out = []
    for n in np.unique(counts):
        idx = torch.from_numpy(np.flatnonzero(counts == n))
        idx = idx[torch.randperm(len(idx), generator=gen)]
        out.extend((idx[s : s + batch_size], int(n)) for s in range(0, len(idx), batch_size))
    order = torch.randperm(len(out), generator=gen).tolist()
    return [out[i] for i in order]


def _losses(out, cls, slot, R, n_markers: int, F, flip):
    """Class and slot cross-entropies; rotation: ``min(‖R̂ − R‖², ‖flip(R̂) − R‖²)`` (the
    regression is taken modulo the planar flip, which weak perspective cannot see) plus the
    binary cross-entropy of the flip head on which of the two is right."""
    l_cls = F.cross_entropy(out.class_logits, cls)
    valid = slot >= 0
    l_slot = F.cross_entropy(out.slot_logits[valid], slot[valid])
    known = cls < n_markers
    if known.any():
        Rp = out.R_view_marker[known]
        e1 = ((Rp - R[known]) ** 2).sum((1, 2))
        e2 = ((flip(Rp) - R[known]) ** 2).sum((1, 2))
        l_rot = torch_min(e1, e2).mean()
        target = (e2 < e1).to(Rp.dtype).detach()
        l_rot = l_rot + 0.5 * F.binary_cross_entropy_with_logits(out.flip_logit[known], target)
    else:
        l_rot = out.R_view_marker.sum() * 0.0
    return l_cls, l_slot, l_rot


def torch_min(a, b):
    return (a + b - (a - b).abs()) / 2


def train_recognizer(
    markers: Sequence,
    camera,
    config: TrainConfig | None = None,
    dataset_config: DatasetConfig | None = None,
    progress: bool = True,
) -> TrainResult:
    """Train a :class:`RecognizerNet` for ``markers`` as seen by ``camera`` (a PinholeCamera).

    ``progress`` shows a tqdm bar (on stderr).  Restores torch's thread count and determinism
    flag afterwards.
    """
    torch = require_torch()
    from tqdm import tqdm

    from navigation.neural.evaluate import evaluate_samples
    from navigation.neural.model import ModelConfig, RecognizerNet, count_parameters, flip

    config = config or TrainConfig()
    dataset_config = dataset_config or DatasetConfig()
    F = torch.nn.functional
    old_threads = torch.get_num_threads()
    old_det = torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(config.threads)
    torch.use_deterministic_algorithms(True)
    try:
        torch.manual_seed(config.seed)
        gen = torch.Generator().manual_seed(config.seed)
        n_slots = sum(len(np.asarray(m.leds)) for m in markers)
        mcfg = ModelConfig(len(markers), n_slots, config.hidden, config.layers)
        model = RecognizerNet(mcfg)
        opt = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
        first = training_set(
            markers, camera, config.samples_per_epoch, config.seed, dataset_config, config.grid
        )
        steps_per_epoch = len(_batches(first.mask.sum(1), config.batch_size, gen, torch))
        total = int(steps_per_epoch * config.epochs * 1.05)
        sched = torch.optim.lr_scheduler.OneCycleLR(
            opt, max_lr=config.lr, total_steps=total, pct_start=0.15
        )
        history: list[dict] = []
        t0 = time.perf_counter()
        bar = tqdm(total=total, desc="train recognizer", unit="batch", disable=not progress)
        for epoch in range(config.epochs):
            data = (
                first
                if epoch == 0
                else training_set(
                    markers,
                    camera,
                    config.samples_per_epoch,
                    config.seed * 7919 + epoch,
                    dataset_config,
                    config.grid,
                )
            )
            q, mask, cls, slot, R = to_tensors(data, torch)
            model.train()
            sums = np.zeros(3)
            n_batches = 0
            for idx, n in _batches(data.mask.sum(1), config.batch_size, gen, torch):
                out = model(q[idx, :n], mask[idx, :n])
                l_cls, l_slot, l_rot = _losses(
                    out, cls[idx], slot[idx, :n], R[idx], len(markers), F, flip
                )
                loss = l_cls + config.slot_weight * l_slot + config.rot_weight * l_rot
                opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
                opt.step()
                sched.step()
                sums += (l_cls.item(), l_slot.item(), l_rot.item())
                n_batches += 1
                bar.update(1)
            sums /= max(n_batches, 1)
            history.append(
                {
                    "epoch": epoch + 1,
                    "loss_class": sums[0],
                    "loss_slot": sums[1],
                    "loss_rot": sums[2],
                    "seconds": time.perf_counter() - t0,
                }
            )
            bar.set_postfix(cls=f"{sums[0]:.3f}", slot=f"{sums[1]:.3f}", rot=f"{sums[2]:.3f}")
        bar.close()
        model.eval()
        rng = np.random.default_rng(10**6 + config.seed)
        nv = config.validation_samples
        full = marker_samples(markers, camera, rng, nv, config=dataset_config, hidden=0, strays=0)
        one = marker_samples(markers, camera, rng, nv, config=dataset_config, hidden=1, strays=0)
        one = one.subset(~one.congruent & (one.marker >= 0))
        strays = stray_samples(markers, camera, rng, nv, dataset_config)
        strays = strays.subset(strays.mask.sum(1) >= 4)
        figures = {
            "full_markers": evaluate_samples(model, full, len(markers)),
            "one_led_hidden": evaluate_samples(model, one, len(markers)),
            "stray_clusters_4plus": evaluate_samples(model, strays, len(markers)),
        }
        metadata = {
            "train_config": asdict(config),
            "dataset_config": {
                k: list(v) if isinstance(v, tuple) else v for k, v in asdict(dataset_config).items()
            },
            "camera_K": np.asarray(camera.K).tolist(),
            "parameters": count_parameters(model),
            "train_seconds": time.perf_counter() - t0,
            "history": history,
            "validation": figures,
        }
        return TrainResult(model, history, metadata)
    finally:
        torch.set_num_threads(old_threads)
        torch.use_deterministic_algorithms(old_det)
