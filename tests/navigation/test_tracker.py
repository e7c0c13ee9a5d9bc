"""The tracker on simulated IR images: blobs → stereo → identification → poses."""

import numpy as np
import pytest

from navigation.bench_tracking import make_scenes, render
from navigation.blobs import BlobConfig
from navigation.camera import bumblebee2
from navigation.frames import StereoFrame
from navigation.marker_pose import MarkerStatus
from navigation.markers import default_markers
from navigation.simcam import SimulatedStereoCamera
from navigation.tracker import Tracker, TrackerConfig, TrackingResult
from planning import se3
from planning.errors import InputError, ShapeError

RIG = bumblebee2()
MARKERS = default_markers()


@pytest.fixture(scope="module")
def tracker():
    return Tracker(RIG, MARKERS)


def test_image_based_tracking_accuracy(tracker):
    cam = SimulatedStereoCamera(RIG, seed=11)
    scenes = make_scenes(RIG, MARKERS, 40, seed=11)
    frames = render(cam, MARKERS, scenes, stray=3)
    found, pos, rot = 0, [], []
    for k, (frame, poses) in enumerate(zip(frames, scenes)):
        res = tracker.process(frame)
        assert isinstance(res, TrackingResult)
        assert res.timestamp == pytest.approx(k / 48.0)
        assert list(res.markers) == ["T", "L", "Seven"]
        for m, T in zip(MARKERS, poses):
            mp = res.markers[m.name]
            assert mp.timestamp == res.timestamp
            if not mp.has_pose:
                continue
            led_err = np.linalg.norm(
                se3.apply(mp.T_cam_marker, m.leds) - se3.apply(T, m.leds), axis=1
            )
            assert led_err.max() < 10e-3  # never a wrong identification
            found += 1
            pos.append(np.linalg.norm(mp.T_cam_marker[:3, 3] - T[:3, 3]))
            rot.append(se3.rotation_distance(mp.T_cam_marker, T))
            idx = res.point_index[m.name]
            assert len(idx) == len(mp.leds_used)
            np.testing.assert_allclose(
                res.points.points[list(idx)], se3.apply(T, m.leds[list(mp.leds_used)]), atol=3e-3
            )
    frac = found / (3 * len(frames))
    pos_rms = np.sqrt(np.mean(np.square(pos)))
    print(
        f"images: identified {frac:.3f}, position RMS {pos_rms * 1e3:.3f} mm, "
        f"rotation RMS {np.degrees(np.sqrt(np.mean(np.square(rot)))):.3f}°"
    )
    assert frac >= 0.95  # the rest: LED spots lost to strays or stereo (status partial/missing)
    assert pos_rms <= 0.5e-3


def test_frames_without_markers_are_missing(tracker):
    cam = SimulatedStereoCamera(RIG, seed=3)
    dark = cam.render(np.zeros((0, 3)), stray=0, timestamp=2.0)
    strays = cam.render(np.zeros((0, 3)), stray=8, timestamp=3.0)
    for frame in (dark, strays):
        res = tracker.process(frame)
        assert all(p.status is MarkerStatus.MISSING for p in res.markers.values())
        assert all(p.timestamp == frame.timestamp for p in res.markers.values())


def test_marker_facing_away_is_not_reported(tracker):
    cam = SimulatedStereoCamera(RIG, seed=4)
    L = MARKERS[1]
    T = se3.make_transform(np.diag([1.0, -1.0, -1.0]), (0.0, 0.0, 0.5))  # faces the camera
    leds = se3.apply(T, L.leds)
    toward = np.repeat((T[:3, :3] @ L.normal)[None], 5, axis=0)
    assert tracker.process(cam.render(leds, toward)).markers["L"].status is MarkerStatus.OK
    away = cam.render(leds, -toward)  # LEDs shine away: not drawn
    assert tracker.process(away).markers["L"].status is MarkerStatus.MISSING


def test_occluded_leds_give_partial_then_ok(tracker):
    cam = SimulatedStereoCamera(RIG, seed=5)
    scene = make_scenes(RIG, MARKERS, 1, seed=5)[0]
    leds = np.vstack([se3.apply(T, m.leds) for m, T in zip(MARKERS, scene)])
    normals = np.vstack(
        [np.repeat((T[:3, :3] @ m.normal)[None], 5, axis=0) for m, T in zip(MARKERS, scene)]
    )
    occluded = np.zeros(15, dtype=bool)
    occluded[1] = True  # the T's centre LED
    res = tracker.process(cam.render(leds, normals, occluded=occluded, timestamp=0.0))
    assert res.markers["T"].status is MarkerStatus.PARTIAL
    assert res.markers["T"].leds_used == (0, 2, 3, 4)
    res = tracker.process(cam.render(leds, normals, timestamp=0.02))
    assert res.markers["T"].status is MarkerStatus.OK and res.markers["T"].timestamp == 0.02


def test_bad_frames_and_config(tracker):
    with pytest.raises(ShapeError, match=r"frame\.left: got shape \(240, 320\)"):
        small = np.zeros((240, 320), np.uint8)
        tracker.process(StereoFrame(small, small))
    with pytest.raises(InputError, match="frame"):
        tracker.process(np.zeros((480, 640), np.uint8))
    with pytest.raises(InputError, match="rig"):
        Tracker("rig.yaml")
    with pytest.raises(InputError, match=r"markers\[0\]"):
        Tracker(RIG, ["T"])
    with pytest.raises(InputError, match="epipolar_tol_px"):
        TrackerConfig(epipolar_tol_px=0.0)
    with pytest.raises(InputError, match="centroid_noise_px"):
        TrackerConfig(centroid_noise_px=-1.0)
    # a saturated image is refused by the blob stage with a specific error
    white = np.full((480, 640), 255, np.uint8)
    with pytest.raises(InputError, match="overexposed"):
        Tracker(RIG, MARKERS, TrackerConfig(blob=BlobConfig())).process(StereoFrame(white, white))
