"""LED spot detection (paper III.B.1, Fig. 8): accuracy, exactness of the fast path, filters."""

import cv2
import numpy as np
import pytest
from scipy.spatial.distance import cdist

import navigation.vision.blobs as blobs_module
from navigation.sim.camera import SimCameraConfig, SimulatedStereoCamera
from navigation.vision.blobs import BlobConfig, Blobs, detect_blobs, detect_blobs_pair
from navigation.vision.camera import bumblebee2
from planning.errors import InputError, ShapeError


@pytest.fixture(scope="module")
def rig():
    return bumblebee2()


def grid_scene(rig, z_range, seed):
    """LEDs on a 28 px grid over the left image (random sub-pixel offsets), facing the camera."""
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.arange(-7, 8) * 28.0, np.arange(-5, 6) * 28.0)
    px = np.stack(
        [
            gx.ravel() + 319.5 + rng.uniform(-0.5, 0.5, gx.size),
            gy.ravel() + 239.5 + rng.uniform(-0.5, 0.5, gx.size),
        ],
        axis=1,
    )
    rays = rig.left.rays(px)
    z = rng.uniform(*z_range, len(px))
    leds = rays * (z / rays[:, 2])[:, None]
    return leds, np.tile([0.0, 0.0, -1.0], (len(leds), 1))


def centroid_errors(rig, sim_config, z_range, seed=0):
    cam = SimulatedStereoCamera(rig, sim_config, seed=seed)
    leds, normals = grid_scene(rig, z_range, seed)
    frame = cam.render(leds, normals)
    truth = cam.render_points(leds, normals)
    blobs = detect_blobs(frame.left)
    assert blobs.count == truth.visible_left.sum()
    d = cdist(truth.left_px[truth.visible_left], blobs.centroids)
    # one blob per LED, each nearest to its own LED
    assert len(set(d.argmin(axis=1))) == blobs.count
    return d.min(axis=1), blobs


@pytest.mark.parametrize("z_range", [(0.3, 0.4), (0.5, 0.6), (0.8, 0.9)])
@pytest.mark.parametrize("flux", [2200.0, 660.0])  # saturated spots / unsaturated (peak 100-200)
def test_subpixel_centroid_on_noise_free_spots(rig, z_range, flux):
    cfg = SimCameraConfig(read_noise=0.0, shot_noise=False, led_flux_1m=flux)
    err, blobs = centroid_errors(rig, cfg, z_range)
    assert err.max() <= 0.1, err.max()
    assert np.sqrt(np.mean(err**2)) <= 0.05
    if flux > 1000:
        assert (blobs.peak == 255).all()  # saturated cores: the centroid is still sub-pixel
    else:
        assert (blobs.peak < 255).all()
    np.testing.assert_allclose(blobs.elongation, 1.0, atol=0.15)


def test_centroid_with_sensor_noise(rig):
    err, _ = centroid_errors(rig, SimCameraConfig(), (0.4, 0.8), seed=3)
    assert np.sqrt(np.mean(err**2)) <= 0.05
    assert err.max() <= 0.15


def _reference(img, cfg):
    """Full-image pipeline (image in a dark plane), the definition the fast path must match."""
    P = 10
    _, mask = cv2.threshold(img, cfg.threshold, 255, cv2.THRESH_BINARY)
    mask = cv2.copyMakeBorder(mask, P, P, P, P, cv2.BORDER_CONSTANT, value=0)
    k = np.ones((cfg.kernel, cfg.kernel), np.uint8)
    kw = {"borderType": cv2.BORDER_CONSTANT, "borderValue": 0}
    if cfg.morphology in ("open", "open-close"):
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, k, **kw)
    if cfg.morphology in ("close", "open-close"):
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, k, **kw)
    n, lab = cv2.connectedComponents(mask, connectivity=8)
    lab = lab[P:-P, P:-P]
    fg = img > cfg.threshold
    lab_fg = lab[fg]
    w = img[fg].astype(float) - cfg.threshold
    ys, xs = np.nonzero(fg)
    area = np.bincount(lab_fg, minlength=n)
    area[0] = 0
    sw = np.bincount(lab_fg, w, minlength=n)
    sel = np.flatnonzero(area > 0)
    cx = np.bincount(lab_fg, w * xs, minlength=n)[sel] / sw[sel]
    cy = np.bincount(lab_fg, w * ys, minlength=n)[sel] / sw[sel]
    return np.sort(np.round(np.c_[cx, cy], 6), axis=0), np.sort(area[sel])


@pytest.mark.parametrize("packing", ["bands", "clusters"])
@pytest.mark.parametrize("morphology", ["none", "close", "open", "open-close"])
@pytest.mark.parametrize("kernel", [3, 5])
def test_compacted_labelling_equals_full_image(monkeypatch, packing, morphology, kernel):
    """Both compactions of the fast path give exactly the full-image components."""
    monkeypatch.setattr(blobs_module, "_CROWDED", 1e12 if packing == "bands" else 0.0)
    monkeypatch.setattr(blobs_module, "_CROWDED_ROWS", 1e12 if packing == "bands" else 0.0)
    rng = np.random.default_rng(kernel)
    cfg = BlobConfig(
        threshold=60,
        min_peak=0,
        morphology=morphology,
        kernel=kernel,
        min_area=1,
        max_elongation=1e9,
        reject_border=False,
        max_foreground_fraction=1.0,
    )
    for trial in range(25):
        images = []
        for _ in range(2):
            img = np.zeros((90, 120), np.uint8)
            m = (rng.random(img.shape) < rng.uniform(0.005, 0.06)).astype(np.uint8)
            if trial % 2:
                m = cv2.dilate(m, np.ones((2, 2), np.uint8))
            img[m > 0] = rng.integers(61, 256, int((m > 0).sum()))
            images.append(img)
        single = detect_blobs(images[0], cfg)
        pair = detect_blobs_pair(images[0], images[1], cfg)
        for img, blobs in ((images[0], single), (images[0], pair[0]), (images[1], pair[1])):
            ref_c, ref_a = _reference(img, cfg)
            got = np.sort(np.round(blobs.centroids, 6), axis=0)
            assert got.shape == ref_c.shape
            np.testing.assert_allclose(got, ref_c, atol=1e-5)
            np.testing.assert_array_equal(np.sort(blobs.areas), ref_a)


def test_pair_equals_two_single_calls(rig):
    cam = SimulatedStereoCamera(rig, seed=4)
    leds, normals = grid_scene(rig, (0.4, 0.7), 4)
    frame = cam.render(leds[::3], normals[::3], stray=5)
    left, right = detect_blobs_pair(frame.left, frame.right)
    for a, b in ((left, detect_blobs(frame.left)), (right, detect_blobs(frame.right))):
        for fa, fb in zip(a, b):
            np.testing.assert_allclose(fa, fb, rtol=0, atol=1e-9)


def test_empty_and_noise_only_images():
    assert detect_blobs(np.zeros((480, 640), np.uint8)).count == 0
    noise = np.clip(np.random.default_rng(0).normal(8, 2, (480, 640)), 0, 255).astype(np.uint8)
    empty = detect_blobs(noise)
    assert empty.count == 0
    assert empty.centroids.shape == (0, 2)
    a, b = detect_blobs_pair(noise, np.zeros((480, 640), np.uint8))
    assert a.count == b.count == 0


def spot(img, x, y, sigma=1.5, peak=200.0, elong=1.0, angle=0.0):
    yy, xx = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
    c, s = np.cos(angle), np.sin(angle)
    a = (c * (xx - x) + s * (yy - y)) / (sigma * elong)
    b = (-s * (xx - x) + c * (yy - y)) / sigma
    val = peak * np.exp(-0.5 * (a * a + b * b))
    np.maximum(img, np.clip(val, 0, 255).astype(np.uint8), out=img)


def test_area_shape_peak_and_border_filters():
    img = np.zeros((100, 140), np.uint8)
    spot(img, 30.3, 40.6)  # a good LED spot
    img[80, 20] = 255  # hot pixel: area 1
    spot(img, 90.0, 50.0, sigma=1.2, elong=5.0, angle=0.4)  # a streak
    spot(img, 60.0, 80.0, peak=45.0, sigma=2.0)  # faint: above threshold, below min_peak
    spot(img, 0.5, 60.0)  # cut by the image border
    blobs = detect_blobs(img)
    assert blobs.count == 1
    np.testing.assert_allclose(blobs.centroids[0], [30.3, 40.6], atol=0.05)
    everything = detect_blobs(
        img, BlobConfig(min_area=1, max_elongation=100.0, min_peak=0, reject_border=False)
    )
    assert everything.count == 5
    streak = everything.elongation.argmax()
    assert everything.elongation[streak] > 3.0
    big = detect_blobs(img, BlobConfig(max_area=10))
    assert big.count == 0


def test_closing_joins_a_fragmented_spot():
    img = np.zeros((40, 40), np.uint8)
    spot(img, 20.0, 20.0, sigma=2.0, peak=250)
    img[20, :] = 0  # a dead row splits the spot in two
    none = detect_blobs(img, BlobConfig(morphology="none"))
    closed = detect_blobs(img, BlobConfig(morphology="close"))
    assert none.count == 2
    assert closed.count == 1
    np.testing.assert_allclose(closed.centroids[0], [20.0, 20.0], atol=0.05)


def test_opening_removes_thin_lines():
    img = np.zeros((40, 60), np.uint8)
    img[10, 5:50] = 200  # a one-pixel-wide scratch
    spot(img, 30.0, 25.0)
    cfg = dict(max_elongation=1e3)
    assert detect_blobs(img, BlobConfig(morphology="none", **cfg)).count == 2
    opened = detect_blobs(img, BlobConfig(morphology="open", **cfg))
    assert opened.count == 1


def test_subset():
    img = np.zeros((50, 80), np.uint8)
    spot(img, 20.0, 20.0)
    spot(img, 60.0, 30.0)
    blobs = detect_blobs(img)
    assert blobs.count == 2
    one = blobs.subset(blobs.centroids[:, 0] > 40)
    assert one.count == 1 and isinstance(one, Blobs)
    np.testing.assert_allclose(one.centroids[0], [60.0, 30.0], atol=0.05)


def test_refused_images():
    with pytest.raises(
        InputError, match=r"image: got 100.0% of the pixels above threshold 30.*overexposed"
    ):
        detect_blobs(np.full((48, 64), 255, np.uint8))
    with pytest.raises(InputError, match=r"right: got 100.0%"):
        detect_blobs_pair(np.zeros((48, 64), np.uint8), np.full((48, 64), 200, np.uint8))
    with pytest.raises(ShapeError, match=r"image: got dtype uint16, expected dtype uint8"):
        detect_blobs(np.zeros((48, 64), np.uint16))
    with pytest.raises(ShapeError, match=r"image: got shape \(48, 64, 3\) \(3 channels\)"):
        detect_blobs(np.zeros((48, 64, 3), np.uint8))
    with pytest.raises(ShapeError, match=r"left: got shape \(64,\)"):
        detect_blobs_pair(np.zeros(64, np.uint8), np.zeros((48, 64), np.uint8))
    with pytest.raises(ShapeError, match=r"image: got list"):
        detect_blobs([[0, 1]])
    with pytest.raises(ShapeError, match=r"image: .*non-empty"):
        detect_blobs(np.zeros((0, 5), np.uint8))


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"threshold": 300}, r"threshold: got 300, expected an integer 0..254"),
        ({"threshold": 30.5}, r"threshold"),
        ({"min_peak": -1}, r"min_peak: got -1"),
        (
            {"background": 50.0},
            r"background: got 50, expected None or a level in \[0, threshold=30\]",
        ),
        ({"morphology": "erode"}, r"morphology: got erode, expected one of"),
        ({"kernel": 2}, r"kernel: got 2, expected an odd integer"),
        ({"min_area": 10, "max_area": 5}, r"min_area: got \(10, 5\)"),
        ({"max_elongation": 0.5}, r"max_elongation: got 0.5"),
        ({"max_foreground_fraction": 0.0}, r"max_foreground_fraction"),
        ({"connectivity": 6}, r"connectivity: got 6, expected 4 or 8"),
    ],
)
def test_config_validation(kwargs, pattern):
    with pytest.raises(InputError, match=pattern):
        BlobConfig(**kwargs)


def test_background_level_changes_weights_not_the_centre():
    img = np.zeros((40, 40), np.uint8)
    spot(img, 19.7, 20.2, sigma=1.8, peak=180)
    a = detect_blobs(img)
    b = detect_blobs(img, BlobConfig(background=0.0))
    np.testing.assert_allclose(a.centroids, [[19.7, 20.2]], atol=0.05)
    np.testing.assert_allclose(b.centroids, [[19.7, 20.2]], atol=0.05)
    assert b.flux[0] > a.flux[0]
