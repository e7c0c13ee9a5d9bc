"""The compiled spot kernels: the numpy path's spots to the last bit, a Gaussian spot's
centroid, and the backend switch."""

import numpy as np
import pytest

from navigation.markers.geometry import default_markers
from navigation.sim.bench_tracking import make_scenes, render
from navigation.sim.camera import SimCameraConfig, SimulatedStereoCamera
from navigation.vision import kernels
from navigation.vision.blob_sums import component_sums
from navigation.vision.blobs import BlobConfig, Blobs, detect_blobs_pair
from navigation.vision.camera import bumblebee2
from navigation.vision.windows import clip_windows, detect_blobs_windows
from planning.errors import InputError

pytest.importorskip("numba")

#: compiled once, on one xdist worker (tests/conftest.py)
pytestmark = pytest.mark.xdist_group("numba_kernels")

RIG = bumblebee2()
SIZE = RIG.left.image_size
PAD = BlobConfig().reach + 1


@pytest.fixture
def backend():
    """Run a block on one backend (``with`` not needed: restored after the test)."""
    before = kernels.backend()
    yield kernels.set_backend
    kernels.set_backend(before)


@pytest.fixture(scope="module")
def frames():
    cam = SimulatedStereoCamera(RIG, SimCameraConfig(centroid_noise_px=0.1), seed=11)
    ms = default_markers()
    return render(cam, ms, make_scenes(RIG, ms, 8, seed=11), stray=12)


def _sorted(b: Blobs) -> Blobs:
    return b.subset(np.lexsort(b.centroids.T[::-1]))


def _both(backend, fn):
    backend("numpy")
    a = fn()
    backend("numba")
    return a, fn()


def _assert_same(a: Blobs, b: Blobs) -> None:
    assert a.count == b.count
    a, b = _sorted(a), _sorted(b)
    for fa, fb in zip(a, b):
        assert fa.dtype == fb.dtype
    # the same sums in the same order: equal to the last bit (1e-9 px asserted)
    np.testing.assert_allclose(b.centroids, a.centroids, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(b.areas, a.areas)
    np.testing.assert_array_equal(b.peak, a.peak)
    np.testing.assert_allclose(b.flux, a.flux, rtol=1e-15)
    np.testing.assert_allclose(b.elongation, a.elongation, rtol=1e-12)


@pytest.mark.parametrize(
    "cfg",
    [
        BlobConfig(),
        BlobConfig(morphology="none"),
        BlobConfig(morphology="open-close"),
        BlobConfig(morphology="open", kernel=5),
        BlobConfig(connectivity=4, background=10.0),
    ],
    ids=["close", "none", "open-close", "open5", "conn4"],
)
def test_window_kernel_gives_the_numpy_spots(frames, backend, cfg):
    """Windows around the spots, windows at the image border, one window over the whole
    image: the kernel's spots are the numpy path's (centroids, areas, peaks, fluxes,
    elongations), in another order."""
    rng = np.random.default_rng(0)
    n = 0
    for f in frames:
        full = detect_blobs_pair(f.left, f.right, cfg)
        half = rng.uniform(6.0, 30.0)
        cases = [tuple(clip_windows(np.c_[b.centroids - half, b.centroids + half], SIZE, PAD)
                       for b in full)]  # fmt: skip
        cases.append(([(0, 0, SIZE[0], SIZE[1])], [(0, 0, SIZE[0], SIZE[1])]))
        cases.append(([(0, 0, 40, 480), (600, 0, 640, 60)], [(2, 3, 5, 9)]))  # borders, narrow
        for wins in cases:
            a, b = _both(backend, lambda f=f, w=wins: detect_blobs_windows(f.left, f.right, w, cfg))
            for x, y in zip(a, b):
                _assert_same(x, y)
                n += x.count
    assert n > 100


_WHOLE64 = ([(0, 0, 64, 64)], [])


def test_a_gaussian_spot_centroid(backend):
    """A sampled Gaussian spot at a known sub-pixel position: the kernel's centroid is the
    numpy path's and within 0.03 px of the truth (the 8-bit rounding and the threshold's
    cut of the tail bias it by ≈ 0.02 px)."""
    yy, xx = np.mgrid[0:64, 0:64]
    for cx, cy in ((31.3, 30.8), (20.55, 41.02), (40.0, 22.5)):
        img = np.rint(220.0 * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * 2.2**2)))
        img = img.astype(np.uint8)
        cfg = BlobConfig(threshold=20, background=0.0)
        a, b = _both(backend, lambda i=img, c=cfg: detect_blobs_windows(i, i, _WHOLE64, c))
        assert b[0].count == 1 and b[1].count == 0
        np.testing.assert_allclose(b[0].centroids, a[0].centroids, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b[0].centroids[0], (cx, cy), rtol=0, atol=0.03)
        assert b[0].elongation[0] < 1.05 and b[0].peak[0] >= 200  # round


def test_component_sums_kernel(backend):
    """The full frame's per-component sums: the numpy path's numbers."""
    rng = np.random.default_rng(2)
    lab = rng.integers(0, 40, 3000).astype(np.intp)
    xf = rng.uniform(0, 640, 3000)
    yf = rng.uniform(0, 480, 3000)
    vals = rng.integers(31, 256, 3000).astype(np.uint8)
    cfg = BlobConfig(max_elongation=1.8)
    a, b = _both(backend, lambda: component_sums(lab, 40, xf, yf, vals, cfg))
    for fa, fb in zip(a, b):
        assert fa.dtype == fb.dtype
        np.testing.assert_allclose(fb, fa, rtol=1e-13, atol=0)
    assert a.ok.any() and not a.ok.all()


def test_backend_switch(backend, monkeypatch):
    assert kernels.HAVE_NUMBA
    assert backend("numba") in ("numba", "numpy") and kernels.enabled()
    assert kernels.warm_up() == "numba"
    assert backend("numpy") == "numba" and not kernels.enabled()
    assert kernels.warm_up() == "numpy"
    with pytest.raises(InputError, match=r"backend.*fortran"):
        kernels.set_backend("fortran")
    monkeypatch.setenv("DENTNAV_KERNELS", "numpy")
    assert kernels._initial() == "numpy"
    monkeypatch.setenv("DENTNAV_KERNELS", "")
    assert kernels._initial() == "numba"
    monkeypatch.setenv("DENTNAV_KERNELS", "cuda")
    with pytest.raises(InputError, match=r"DENTNAV_KERNELS.*cuda"):
        kernels._initial()
    monkeypatch.setattr(kernels, "HAVE_NUMBA", False)
    monkeypatch.setenv("DENTNAV_KERNELS", "numba")
    with pytest.raises(ImportError, match="pip install"):
        kernels._initial()
    with pytest.raises(ImportError):
        kernels.set_backend("numba")
