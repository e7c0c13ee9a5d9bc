"""The fast paths of the neural recognizer agree with their references.

- :class:`~navigation.neural.npnet.NumpyNet` (the default backend) against the torch
  :class:`~navigation.neural.model.RecognizerNet` it copies, on random and on real clusters;
- the per-frame memo (:class:`~navigation.neural.framecache.FrameCache`) against fresh calls;
- ``clusters.cluster_blobs``' dense components against scipy's;
- the pruned assignment search of ``identify.refine_labels`` against fitting every assignment;
- ``identify_neural`` with the numpy backend against the torch backend on rendered frames.
"""

import subprocess
import sys
from itertools import permutations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from navigation.markers.batch_fit import batch_rigid_fit  # noqa: E402
from navigation.markers.geometry import default_markers  # noqa: E402
from navigation.neural.candidates import run_model  # noqa: E402
from navigation.neural.clusters import cluster_blobs  # noqa: E402
from navigation.neural.dataset import marker_samples, stray_samples  # noqa: E402
from navigation.neural.framecache import FrameCache  # noqa: E402
from navigation.neural.identify import (  # noqa: E402
    NeuralIdentifyConfig,
    identify_neural,
    refine_labels,
)
from navigation.neural.model import ModelConfig, RecognizerNet  # noqa: E402
from navigation.neural.npnet import NumpyNet, predict  # noqa: E402
from navigation.neural.recognizer import NeuralRecognizer  # noqa: E402
from navigation.sim.bench_recognizer import make_poses  # noqa: E402
from navigation.vision.camera import bumblebee2  # noqa: E402
from planning.errors import InputError  # noqa: E402
from planning.se3 import from_rotvec  # noqa: E402


@pytest.fixture(scope="module")
def rec():
    return NeuralRecognizer.load()


@pytest.fixture(scope="module")
def rec_torch():
    return NeuralRecognizer.load(backend="torch")


def _random_clusters(rng, M, P, scale=0.03):
    q = rng.normal(size=(M, P, 2)) * scale
    mask = np.zeros((M, P), dtype=bool)
    for i, n in enumerate(rng.integers(3, P + 1, size=M)):
        mask[i, :n] = True
    return np.where(mask[..., None], q, 0.0), mask


def _torch_raw(model, q, mask):
    with torch.inference_mode():
        out = model(
            torch.from_numpy(np.asarray(q, dtype=np.float32)), torch.from_numpy(mask.copy())
        )
    return [t.double().numpy() for t in out]


# float32 forward passes in two libraries: each output sums O(100) products per layer over a
# few layers (eps32 = 1.2e-7), and the BLAS build picks the summation order.  Differences of
# 2.8e-5 were seen on one clean machine; 1e-4 bounds that with margin and still catches a
# wrong weight (those differ by > 1e-2).
F32_TOL = 1e-4


@pytest.mark.parametrize("P", [4, 5, 8, 12])
def test_numpy_forward_matches_torch_on_random_clusters(rec, P):
    """Raw logits and rotations to float32 rounding (``F32_TOL``), padded and unpadded."""
    rng = np.random.default_rng(P)
    for q, mask in (_random_clusters(rng, 40, P), (rng.normal(size=(7, P, 2)) * 0.03, None)):
        mask = np.ones(q.shape[:2], dtype=bool) if mask is None else mask
        ref = _torch_raw(rec.model, q, mask)
        got = rec.net(q, mask)
        assert np.abs(got.class_logits - ref[0]).max() < F32_TOL
        assert np.abs(got.slot_logits - ref[1])[mask].max() < F32_TOL
        assert np.abs(got.R_view_marker - ref[2]).max() < F32_TOL
        assert np.abs(got.flip_logit - ref[3]).max() < F32_TOL


def test_numpy_forward_of_an_untrained_model():
    """Any RecognizerNet (other width and depth, random weights) is copied faithfully."""
    torch.manual_seed(7)
    model = RecognizerNet(ModelConfig(4, 22, hidden=32, layers=2)).eval()
    net = NumpyNet.from_module(model)
    q, mask = _random_clusters(np.random.default_rng(8), 25, 9)
    ref = _torch_raw(model, q, mask)
    got = net(q, mask)
    assert got.class_logits.shape == (25, 5) and got.slot_logits.shape == (25, 9, 23)
    assert np.abs(got.class_logits - ref[0]).max() < F32_TOL
    assert np.abs(got.slot_logits - ref[1])[mask].max() < F32_TOL
    assert np.abs(got.R_view_marker - ref[2]).max() < F32_TOL
    with pytest.raises(InputError, match="weights"):
        NumpyNet(model.config, {})


def test_run_model_numpy_matches_torch_on_real_clusters(rec, rec_torch):
    """Probabilities, LED log-probabilities, rotations and flip confidences of held-out marker
    and stray clusters: the same to float32 rounding, the same argmax everywhere but at exact ties."""
    cam = bumblebee2().left
    s = marker_samples(default_markers(), cam, np.random.default_rng(31), 300, hidden=1, strays=1)
    t = stray_samples(default_markers(), cam, np.random.default_rng(32), 60)
    for q, mask in ((s.q, s.mask), (t.q, t.mask)):
        a = run_model(rec.net, q, mask)
        b = run_model(rec_torch.net, q, mask)
        assert np.abs(a.class_prob - b.class_prob).max() < F32_TOL
        lp = np.abs(a.slot_logp - b.slot_logp)[mask]
        assert lp.max() < 4 * F32_TOL
        assert np.abs(a.flip_prob - b.flip_prob).max() < F32_TOL
        assert np.abs(a.R_view_marker - b.R_view_marker).max() < 4 * F32_TOL
        same = a.class_prob.argmax(1) == b.class_prob.argmax(1)
        assert same.mean() >= 0.995


def test_predict_answer_does_not_depend_on_the_other_clusters(rec):
    """Each cluster is computed at its own size: alone or in a mixed batch, bit for bit."""
    q, mask = _random_clusters(np.random.default_rng(5), 30, 9)
    together = predict(rec.net, q, mask)
    for i in (0, 7, 29):
        n = int(mask[i].sum())
        alone = predict(rec.net, q[i : i + 1, :n], mask[i : i + 1, :n])
        assert np.array_equal(alone[0][0], together[0][i])
        assert np.array_equal(alone[1][0], together[1][i, :n])
        assert np.array_equal(alone[2][0], together[2][i])


def test_backend_choice(rec):
    assert isinstance(rec.net, NumpyNet) and rec.backend == "numpy"
    with pytest.raises(InputError, match="backend"):
        NeuralRecognizer(rec.model, rec.markers, backend="onnx")


def test_inference_modules_do_not_import_torch():
    code = (
        "import sys, navigation.neural.npnet, navigation.neural.framecache, "
        "navigation.neural.clusters; assert 'torch' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_dense_clusters_equal_scipy_clusters():
    rng = np.random.default_rng(11)
    for t in range(1500):
        n = int(rng.integers(0, 40))
        px = rng.uniform(0, float(rng.choice([60.0, 200.0, 640.0])), size=(n, 2))
        if n > 2 and t % 4 == 0:
            px[1] = px[0] + [25.0, 0.0]  # a pair exactly at the gap, and a duplicate
            px[2] = px[0]
        gap = float(rng.choice([25.0, rng.uniform(5.0, 80.0)]))
        a, b = cluster_blobs(px, gap, dense=False), cluster_blobs(px, gap, dense=True)
        assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    with pytest.raises(InputError, match="gap_px"):
        cluster_blobs(np.zeros((4, 2)), 0.0)


def _refine_all(model, pts, leds, normal):
    """The reference: fit every assignment, keep the lowest RMS among the usable ones."""
    perms = np.array(list(permutations(range(len(model)), len(leds))))
    fit = batch_rigid_fit(model[perms], np.broadcast_to(pts, (len(perms), len(leds), 3)))
    ok = fit.sv[:, 1] > 1e-2 * fit.sv[:, 0]
    if normal is not None:
        n_cam = fit.R @ np.asarray(normal, dtype=np.float64)
        ok &= np.all(-(pts @ n_cam.T).T / np.linalg.norm(pts, axis=1) > 0.0, axis=1)
    if not ok.any():
        return leds
    return perms[int(np.argmin(np.where(ok, fit.rms, np.inf)))]


def test_pruned_label_refinement_equals_fitting_every_assignment():
    rng = np.random.default_rng(12)
    markers = default_markers()
    for t in range(600):
        m = markers[t % 3]
        k = int(rng.integers(3, 6))
        sel = rng.permutation(5)[:k]
        T = from_rotvec(rng.normal(size=3), rng.normal(size=3) * 0.1 + [0.0, 0.0, 0.5])
        noise = float(rng.choice([1e-5, 3e-4, 2e-3, 1e-2]))
        pts = m.leds[sel] @ T[:3, :3].T + T[:3, 3] + rng.normal(size=(k, 3)) * noise
        leds = rng.permutation(5)[:k]
        normal = m.normal if t % 2 else None
        got = refine_labels(np.asarray(m.leds), pts, leds, normal)
        assert np.array_equal(got, _refine_all(np.asarray(m.leds), pts, leds, normal))


def test_proposals_with_a_frame_cache_equal_fresh_proposals(rec):
    cam = bumblebee2().left
    s = marker_samples(default_markers(), cam, np.random.default_rng(40), 30, hidden=1, strays=2)
    for i in range(len(s)):
        px = s.px[i][s.mask[i]]
        cache = FrameCache()
        fresh = rec.proposals(cam, px)
        for k in range(2):  # the second time from the memo: no new network call
            cached = rec.proposals(cam, px, cache=cache)
            if k == 0:
                calls = cache.calls
            assert cache.calls == calls
            assert [(c.name, c.indices.tolist(), c.leds.tolist()) for c in cached] == [
                (c.name, c.indices.tolist(), c.leds.tolist()) for c in fresh
            ]
            for a, b in zip(cached, fresh):
                assert a.confidence == b.confidence
                assert np.array_equal(a.R_cam_marker, b.R_cam_marker)


def test_identify_neural_numpy_backend_equals_torch_backend(rec, rec_torch):
    """Rendered frames with strays: the same markers, statuses, LEDs and poses."""
    from navigation.sim.camera import SimulatedStereoCamera
    from navigation.vision.blobs import detect_blobs
    from navigation.vision.stereo import match_and_triangulate

    rig = bumblebee2()
    markers = default_markers()
    sim = SimulatedStereoCamera(rig, seed=9)
    rng = np.random.default_rng(9)
    cfg = NeuralIdentifyConfig(monocular=False)
    for c, T in make_poses(rig, markers, 25, rng, np.radians(55.0)):
        m = markers[c]
        leds = m.leds @ T[:3, :3].T + T[:3, 3]
        normals = np.tile(T[:3, :3] @ m.normal, (len(leds), 1))
        occ = np.zeros(len(leds), dtype=bool)
        occ[rng.integers(len(leds))] = rng.random() < 0.5
        frame = sim.render(leds, normals, occ, stray=2)
        bl, br = detect_blobs(frame.left).centroids, detect_blobs(frame.right).centroids
        pts = match_and_triangulate(rig, bl, br)
        a = identify_neural(rec, rig, bl, br, pts, config=cfg)
        b = identify_neural(rec_torch, rig, bl, br, pts, config=cfg)
        for name in a.poses:
            pa, pb = a.poses[name], b.poses[name]
            assert (pa.status, pa.leds_used) == (pb.status, pb.leds_used)
            if pa.has_pose:
                assert np.allclose(pa.T_cam_marker, pb.T_cam_marker, atol=1e-9)
