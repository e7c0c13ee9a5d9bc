"""The network: exact in-image rotation invariance/equivariance by construction; it learns."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from navigation.markers.geometry import default_markers  # noqa: E402
from navigation.neural.candidates import run_model  # noqa: E402
from navigation.neural.dataset import DatasetConfig, marker_samples, stray_samples  # noqa: E402
from navigation.neural.evaluate import evaluate_samples  # noqa: E402
from navigation.neural.model import ModelConfig, RecognizerNet, flip, gram_schmidt  # noqa: E402
from navigation.neural.train import TrainConfig, train_recognizer  # noqa: E402
from navigation.vision.camera import bumblebee2  # noqa: E402
from planning.errors import InputError  # noqa: E402


def _rot2(theta: float):
    c, s = np.cos(theta), np.sin(theta)
    return torch.tensor([[c, -s], [s, c]], dtype=torch.float64)


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    return RecognizerNet(ModelConfig(3, 15, hidden=32, layers=2)).double().eval()


@pytest.mark.parametrize("theta", [0.4, 2.0, -2.9])
def test_outputs_invariant_and_rotation_equivariant(net, theta):
    g = torch.Generator().manual_seed(1)
    q = torch.randn(6, 8, 2, generator=g, dtype=torch.float64) * 0.04
    mask = torch.ones(6, 8, dtype=torch.bool)
    mask[2, 5:] = False
    mask[4, 3:] = False
    R2 = _rot2(theta)
    a, b = net(q, mask), net(q @ R2.T, mask)
    assert torch.allclose(a.class_logits, b.class_logits, atol=1e-9)
    assert torch.allclose(a.slot_logits[mask], b.slot_logits[mask], atol=1e-9)
    assert torch.allclose(a.flip_logit, b.flip_logit, atol=1e-9)
    Rz = torch.eye(3, dtype=torch.float64)
    Rz[:2, :2] = R2
    assert torch.allclose(Rz @ a.R_view_marker, b.R_view_marker, atol=1e-9)


def test_outputs_follow_a_permutation_of_the_points(net):
    g = torch.Generator().manual_seed(2)
    q = torch.randn(3, 7, 2, generator=g, dtype=torch.float64) * 0.04
    mask = torch.ones(3, 7, dtype=torch.bool)
    perm = torch.randperm(7, generator=g)
    a, b = net(q, mask), net(q[:, perm], mask)
    assert torch.allclose(a.class_logits, b.class_logits, atol=1e-9)
    assert torch.allclose(a.slot_logits[:, perm], b.slot_logits, atol=1e-9)


def test_padding_does_not_change_the_answer(net):
    g = torch.Generator().manual_seed(3)
    q = torch.randn(2, 5, 2, generator=g, dtype=torch.float64) * 0.04
    mask = torch.ones(2, 5, dtype=torch.bool)
    qp = torch.cat([q, torch.full((2, 4, 2), 7.0, dtype=torch.float64)], 1)
    mp = torch.cat([mask, torch.zeros(2, 4, dtype=torch.bool)], 1)
    a, b = net(q, mask), net(qp, mp)
    assert torch.allclose(a.class_logits, b.class_logits, atol=1e-9)
    assert torch.allclose(a.R_view_marker, b.R_view_marker, atol=1e-9)


def test_gram_schmidt_and_flip_give_rotations():
    g = torch.Generator().manual_seed(4)
    R = gram_schmidt(torch.randn(10, 3, generator=g), torch.randn(10, 3, generator=g))
    eye = torch.eye(3).expand(10, 3, 3)
    assert torch.allclose(R.transpose(1, 2) @ R, eye, atol=1e-5)
    F = flip(R)
    assert torch.allclose(F.transpose(1, 2) @ F, eye, atol=1e-5)
    assert torch.allclose(torch.linalg.det(F), torch.ones(10), atol=1e-5)
    assert torch.allclose(flip(F), R)
    # same weak-perspective image: the x-y rows of the first two columns agree
    assert torch.allclose(F[:, :2, :2], R[:, :2, :2])


def test_small_training_beats_chance_and_is_deterministic():
    """A model trained here in seconds identifies full markers far above chance (1/3)."""
    cam, markers = bumblebee2().left, default_markers()
    cfg = TrainConfig(
        epochs=3,
        samples_per_epoch=3000,
        batch_size=32,
        hidden=32,
        layers=2,
        threads=1,
        grid=False,
        validation_samples=100,
        lr=3e-3,
    )
    clean = DatasetConfig(stray_probs=(1.0,), fragment_fraction=0.0)  # exact sets + stray clusters
    a = train_recognizer(markers, cam, cfg, clean, progress=False)
    rng = np.random.default_rng(123)
    held = marker_samples(markers, cam, rng, 600, hidden=0, strays=0)
    fig = evaluate_samples(a.model, held, 3)
    assert fig["class_accuracy"] > 0.75, fig
    strays = stray_samples(markers, cam, rng, 300)
    strays = strays.subset(strays.mask.sum(1) >= 5)
    pred = run_model(a.model, strays.q, strays.mask).class_prob.argmax(1)
    assert np.mean(pred == 3) > 0.4  # 4-way chance: 0.25


def test_training_is_deterministic():
    cam, markers = bumblebee2().left, default_markers()
    cfg = TrainConfig(
        epochs=1,
        samples_per_epoch=400,
        hidden=16,
        layers=1,
        threads=1,
        grid=False,
        validation_samples=50,
    )
    a = train_recognizer(markers, cam, cfg, progress=False).model.state_dict()
    b = train_recognizer(markers, cam, cfg, progress=False).model.state_dict()
    c = train_recognizer(markers, cam, TrainConfig(**{**cfg.__dict__, "seed": 1}), progress=False)
    assert all(torch.equal(v, b[k]) for k, v in a.items())
    assert not all(torch.equal(v, c.model.state_dict()[k]) for k, v in a.items())


def test_train_config_errors():
    with pytest.raises(InputError, match="epochs"):
        TrainConfig(epochs=0)
    with pytest.raises(InputError, match="lr"):
        TrainConfig(lr=0.0)
