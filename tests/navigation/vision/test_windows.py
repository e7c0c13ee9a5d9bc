"""Spot detection inside windows: the full frame's spots, exactly, inside the windows only."""

import numpy as np
import pytest

from navigation.markers.geometry import default_markers
from navigation.sim.bench_tracking import make_scenes, render
from navigation.sim.camera import SimCameraConfig, SimulatedStereoCamera
from navigation.vision.blobs import BlobConfig, Blobs, detect_blobs_pair
from navigation.vision.camera import bumblebee2
from navigation.vision.windows import clip_windows, detect_blobs_windows, merge_windows
from planning.errors import InputError, ShapeError

RIG = bumblebee2()
SIZE = RIG.left.image_size
PAD = BlobConfig().reach + 1


@pytest.fixture(scope="module")
def frames():
    cam = SimulatedStereoCamera(RIG, SimCameraConfig(centroid_noise_px=0.1), seed=5)
    ms = default_markers()
    return render(cam, ms, make_scenes(RIG, ms, 12, seed=5), stray=3)


def _sorted(b: Blobs) -> Blobs:
    return b.subset(np.lexsort(b.centroids.T[::-1]))


def _boxes(blobs: Blobs, half: float) -> np.ndarray:
    c = blobs.centroids
    return np.c_[c - half, c + half]


@pytest.mark.parametrize("packing", ["bands", "clusters"])
@pytest.mark.parametrize("morphology", ["close", "open-close", "none"])
def test_windows_around_every_spot_give_the_full_frame_spots(
    frames, morphology, packing, monkeypatch
):
    """Windows around every full-frame spot find the same spots: centroids to float
    rounding (the full frame sums in stacked-canvas rows), areas, peaks and fluxes equal —
    with the canvas compacted in bands or, as crowded canvases are, packed in clusters."""
    import navigation.vision.windows as windows_module

    monkeypatch.setattr(windows_module, "_CROWDED", 1e12 if packing == "bands" else 0.0)
    cfg = BlobConfig(morphology=morphology)
    for f in frames:
        full = detect_blobs_pair(f.left, f.right, cfg)
        wins = tuple(clip_windows(_boxes(b, 14.0), SIZE, PAD) for b in full)
        got = detect_blobs_windows(f.left, f.right, wins, cfg)
        for a, b in zip(full, got):
            assert b.count == a.count > 0
            a, b = _sorted(a), _sorted(b)
            np.testing.assert_allclose(b.centroids, a.centroids, rtol=0, atol=1e-9)
            np.testing.assert_array_equal(b.areas, a.areas)
            np.testing.assert_array_equal(b.peak, a.peak)
            np.testing.assert_allclose(b.flux, a.flux, rtol=1e-12)
            np.testing.assert_allclose(b.elongation, a.elongation, rtol=1e-8)


def test_spots_outside_the_windows_are_not_seen_and_cut_ones_dropped(frames):
    f = frames[0]
    left = detect_blobs_pair(f.left, f.right)[0]
    assert left.count > 10  # 3 markers' LEDs and strays
    keep = left.subset(np.arange(left.count) < 2)  # windows around two left spots only
    wins = (clip_windows(_boxes(keep, 14.0), SIZE, PAD), [])
    got_l, got_r = detect_blobs_windows(f.left, f.right, wins)
    assert got_r.count == 0
    np.testing.assert_allclose(_sorted(got_l).centroids, _sorted(keep).centroids, atol=1e-9)
    # a window through the middle of a spot: the cut spot is dropped, not measured
    x, y = keep.centroids[0]
    cut = [(int(x), int(y) - 12, int(x) + 14, int(y) + 13)]
    got = detect_blobs_windows(f.left, f.right, (cut, []))[0]
    assert not np.any(np.linalg.norm(got.centroids - keep.centroids[0], axis=1) < 3.0)


def test_a_spot_on_the_image_border_is_rejected_as_in_the_full_frame():
    img = np.zeros((60, 80), np.uint8)
    img[20:25, 0:4] = 200  # touches the left border
    img[30:35, 40:45] = 200
    full = detect_blobs_pair(img, img)[0]
    got = detect_blobs_windows(img, img, ([(0, 10, 60, 50)], []))[0]
    assert full.count == got.count == 1
    np.testing.assert_allclose(got.centroids, full.centroids, atol=1e-12)
    np.testing.assert_allclose(got.centroids[0], [42.0, 32.0])


def test_merge_and_clip_windows():
    # two windows closer than the separation merge into their box; a far one stays
    out = merge_windows([(0, 0, 10, 10), (12, 0, 20, 10), (100, 100, 110, 110)], 3)
    assert sorted(out) == [(0, 0, 20, 10), (100, 100, 110, 110)]
    assert merge_windows([(0, 0, 10, 10), (14, 0, 20, 10)], 3) == [(0, 0, 10, 10), (14, 0, 20, 10)]
    # chains merge transitively
    chain = merge_windows([(0, 0, 10, 10), (11, 0, 21, 10), (22, 0, 30, 10)], 3)
    assert chain == [(0, 0, 30, 10)]
    # clipped to the image, covering the float box; outside or non-finite boxes dropped
    got = clip_windows(
        np.array([[-5.2, 3.7, 20.1, 9.0], [700, 10, 720, 20], [np.nan, 0, 5, 5]]), (640, 480), 3
    )
    assert got == [(0, 3, 22, 10)]


def test_bad_windows_raise():
    img = np.zeros((60, 80), np.uint8)
    with pytest.raises(InputError, match=r"windows\[0\].*inside the 80×60 image"):
        detect_blobs_windows(img, img, ([(0, 0, 81, 10)], []))
    with pytest.raises(InputError, match=r"windows\[1\]"):
        detect_blobs_windows(img, img, ([], [(5, 5, 5, 9)]))  # empty
    with pytest.raises(ShapeError, match=r"windows\[0\]"):
        detect_blobs_windows(img, img, ([(0, 0, 10)], []))
    with pytest.raises(ShapeError, match="left"):
        detect_blobs_windows(img.astype(float), img, ([], []))
    empty = detect_blobs_windows(img, img, ([(0, 0, 80, 60)], [(0, 0, 80, 60)]))
    assert empty[0].count == empty[1].count == 0
