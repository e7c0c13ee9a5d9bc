"""The tracker on simulated IR images: blobs → stereo → identification → poses."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from navigation.markers.geometry import default_markers
from navigation.markers.pose import MarkerStatus
from navigation.sim.bench_tracking import make_scenes, render
from navigation.sim.camera import SimulatedStereoCamera
from navigation.sim.scene import DEFAULT_ROLES, simulated_pose_source
from navigation.tracking.tracker import Tracker, TrackerConfig, TrackingResult
from navigation.vision.blobs import BlobConfig
from navigation.vision.camera import bumblebee2
from navigation.vision.frames import StereoFrame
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
    with pytest.raises(InputError, match="continuity_rel"):
        TrackerConfig(continuity_rel=0.0)
    with pytest.raises(InputError, match="centroid_noise_px"):
        TrackerConfig(centroid_noise_px=-1.0)
    with pytest.raises(InputError, match="suspect_elongation_delta"):
        TrackerConfig(suspect_elongation_delta=0.0)
    with pytest.raises(InputError, match="suspect_elongation"):
        TrackerConfig(suspect_elongation=0.5)
    with pytest.raises(InputError, match="prior_max_age_s"):
        TrackerConfig(prior_max_age_s=-1.0)
    # a saturated image is refused by the blob stage with a specific error
    white = np.full((480, 640), 255, np.uint8)
    with pytest.raises(InputError, match="overexposed"):
        Tracker(RIG, MARKERS, TrackerConfig(blob=BlobConfig())).process(StereoFrame(white, white))


# --- merged stray reflections (a wrong pose must never be reported ok) -------------------------


def _add_spot(img, x, y, sigma=1.2, peak=150.0):
    """A stray reflection (round Gaussian spot) added to an 8-bit image."""
    yy, xx = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
    val = peak * np.exp(-0.5 * ((xx - x) ** 2 + (yy - y) ** 2) / sigma**2)
    return np.clip(img + val, 0, 255).astype(np.uint8)


FACING = Rotation.from_euler("x", 180, degrees=True) * Rotation.from_euler("y", 15, degrees=True)
NO_SUSPECT = TrackerConfig(
    suspect_elongation_delta=math.inf, suspect_elongation=math.inf, refine_poses=False
)


@pytest.mark.parametrize(("name", "led", "dx"), [("L", 4, 2.5), ("L", 4, -2.5), ("T", 2, 2.5)])
def test_stray_merged_with_an_led_spot(name, led, dx):
    """The reported failure (sim_scene: 4–6° off, reported ok with all 5 LEDs): a stray spot
    overlapping one LED's spot in the right image shifts its centroid along the row, hence
    the LED's depth, and the rigid fit turns the marker about its other LEDs to follow.
    The merged spot is elongated, its left twin round: the point is suspect, and the marker
    is posed without it (partial) or, for the L's foot (its only lever arm), not at all.
    (The SVD pose shows the failure; the noise-weighted refit, which trusts depth less,
    shrinks it ≈ 5× but does not remove it.)"""
    m = next(x for x in MARKERS if x.name == name)
    T = se3.make_transform(FACING, (-0.03, 0.02, 0.55))
    leds = se3.apply(T, m.leds)
    frame = SimulatedStereoCamera(RIG, seed=3).render(
        leds, np.repeat((T[:3, :3] @ m.normal)[None], m.n_leds, axis=0)
    )
    _, pr = RIG.project(leds)
    merged = StereoFrame(frame.left, _add_spot(frame.right, pr[led, 0] + dx, pr[led, 1]), 0.0)
    # without the check: the wrong pose comes out as ok
    bad = Tracker(RIG, MARKERS, NO_SUSPECT).process(merged).markers[name]
    assert bad.status is MarkerStatus.OK
    err_svd = se3.rotation_distance(bad.T_cam_marker, T)
    assert np.degrees(err_svd) > 1.5
    cfg = dataclasses.replace(NO_SUSPECT, refine_poses=True)
    refit = Tracker(RIG, MARKERS, cfg).process(merged).markers[name]
    assert refit.status is MarkerStatus.OK
    assert se3.rotation_distance(refit.T_cam_marker, T) < 0.3 * err_svd
    res = Tracker(RIG, MARKERS).process(merged)
    mp = res.markers[name]
    if name == "L":
        assert mp.status is MarkerStatus.AMBIGUOUS and mp.T_cam_marker is None
    else:
        assert mp.status is MarkerStatus.PARTIAL
        assert led not in mp.leds_used and len(mp.leds_used) == 4
        assert np.degrees(se3.rotation_distance(mp.T_cam_marker, T)) < 0.5


def test_simulated_drilling_scene_has_no_wrong_pose():
    """Regression on the scene where the failure was found (navigation.sim.scene, 2 strays per
    image, seeds 0 and 1: reported at seed 0 frame 189 and seed 1 frame 62; with the scene
    as it is now, the L 18.7° off at seed 0 frame 143, the Seven 8.9° at 137, the L 10.9° at
    seed 1 frame 172...): every reported pose within 1° and 1 mm (every LED) of the truth."""
    roles = {v: k for k, v in DEFAULT_ROLES.items()}
    n_pose = 0
    frames = {0: 200, 1: 180}  # past the frames named above (rendering is the cost)
    for seed, n in frames.items():
        src = simulated_pose_source(DEFAULT_ROLES, n_frames=n, seed=seed)
        for pf in src:
            for name, mp in pf.poses.items():
                if not mp.has_pose:
                    continue
                n_pose += 1
                T = src.scene.pose(roles[name], pf.timestamp)
                geom = src.scene.markers[name]
                led = np.linalg.norm(
                    se3.apply(mp.T_cam_marker, geom.leds) - se3.apply(T, geom.leds), axis=1
                )
                rot = np.degrees(se3.rotation_distance(mp.T_cam_marker, T))
                assert led.max() < 1e-3 and rot < 1.0, (seed, pf.index, name, mp.status, rot)
    assert n_pose >= 0.97 * 3 * sum(frames.values())


# --- continuity: identity through hidden LEDs --------------------------------------------------


def _smooth_sequence(seed, n_frames, full=12, hold=(6, 18), fps=48.0):
    """T, L, Seven moving smoothly 0.3–0.8 m from the rig (sinusoids: up to 90 mm in depth,
    20 mm across, 15° of rotation, periods 1.7–5 s), apart in the images, all LEDs in view.
    After ``full`` frames each marker hides one LED, a different one every ``hold`` frames
    (never the L's foot: four collinear LEDs have no pose, whatever the method).
    Returns (poses per frame, hidden LED per frame and marker (−1: none))."""
    rng = np.random.default_rng(seed)
    while True:
        base = make_scenes(RIG, MARKERS, 1, int(rng.integers(1 << 30)), (0.4, 0.7), 40.0, 150.0)[0]
        amp = rng.uniform([5e-3, 5e-3, 30e-3], [20e-3, 20e-3, 90e-3], size=(3, 3))
        freq = rng.uniform(0.2, 0.6, size=(3, 3))
        phase = rng.uniform(0, 2 * np.pi, size=(3, 3))
        axis = rng.normal(size=(3, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        turn = np.radians(rng.uniform(5, 15, 3))
        rfreq = rng.uniform(0.2, 0.5, 3)
        poses = []
        for k in range(n_frames):
            t = k / fps
            row = []
            for j, T0 in enumerate(base):
                T = T0.copy()
                T[:3, 3] += amp[j] * np.sin(2 * np.pi * freq[j] * t + phase[j])
                R = Rotation.from_rotvec(axis[j] * turn[j] * np.sin(2 * np.pi * rfreq[j] * t))
                T[:3, :3] = R.as_matrix() @ T0[:3, :3]
                row.append(T)
            poses.append(row)
        if all(_in_view(row) for row in poses):
            break
    hidden = np.full((n_frames, 3), -1)
    for j, m in enumerate(MARKERS):
        allowed = [i for i in range(m.n_leds) if not (m.name == "L" and i == 4)]
        k, cur = full + int(rng.integers(0, hold[0])), -1
        while k < n_frames:
            cur = int(rng.choice([i for i in allowed if i != cur]))
            d = int(rng.integers(*hold))
            hidden[k : k + d, j] = cur
            k += d
    return poses, hidden


def _in_view(row):
    centres = []
    for m, T in zip(MARKERS, row):
        q = se3.apply(T, m.leds)
        pl, pr = RIG.project(q)
        if not (0.3 <= q[:, 2].min() and q[:, 2].max() <= 0.8):
            return False
        if not (RIG.left.in_image(pl, 15).all() and RIG.right.in_image(pr, 15).all()):
            return False
        centres.append(pl.mean(axis=0))
    c = np.array(centres)
    return (np.linalg.norm(c[:, None] - c[None], axis=2) + 1e9 * np.eye(3)).min() >= 110


def _render_sequence(seed, n_frames):
    poses, hidden = _smooth_sequence(seed, n_frames)
    cam = SimulatedStereoCamera(RIG, seed=seed)
    frames = []
    for k, (row, hid) in enumerate(zip(poses, hidden)):
        leds = np.vstack([se3.apply(T, m.leds) for m, T in zip(MARKERS, row)])
        normals = np.vstack([np.repeat((T[:3, :3] @ m.normal)[None], 5, 0) for m, T in zip(MARKERS, row)])  # fmt: skip
        occ = np.zeros(15, dtype=bool)
        occ[[5 * j + h for j, h in enumerate(hid) if h >= 0]] = True
        frames.append(cam.render(leds, normals, occ, stray=3, timestamp=k / 48.0))
    return poses, hidden, frames


def _outcomes(tracker, poses, hidden, frames):
    """Per marker and frame with a hidden LED: 'id' (pose within 10 mm at every LED),
    'wrong', or the status; plus the largest LED error [m] of the identified poses."""
    out, worst = [], 0.0
    for row, hid, frame in zip(poses, hidden, frames):
        res = tracker.process(frame)
        for j, (m, T) in enumerate(zip(MARKERS, row)):
            if hid[j] < 0:
                continue
            mp = res.markers[m.name]
            if not mp.has_pose:
                out.append(mp.status.value)
                continue
            e = np.linalg.norm(se3.apply(mp.T_cam_marker, m.leds) - se3.apply(T, m.leds), axis=1)
            out.append("wrong" if e.max() > 10e-3 else "id")
            if e.max() <= 10e-3:
                worst = max(worst, float(e.max()))
    return out, worst


@pytest.fixture(scope="module")
def sequences():
    return [_render_sequence(seed, 100) for seed in (21, 22, 23)]


def test_continuity_identifies_markers_with_hidden_leds(sequences):
    """Markers seen whole first, then one LED hidden each (changing), 3 strays per image:
    with continuity ≥ 98 % identified, none wrong; frame by frame (global choice only) ≈ 85 %
    here: the views shared by two designs stay ambiguous unless the other marker is found."""
    with_prior, without = [], []
    worst = 0.0
    for poses, hidden, frames in sequences:
        out, w = _outcomes(Tracker(RIG, MARKERS), poses, hidden, frames)
        with_prior += out
        worst = max(worst, w)
        out, _ = _outcomes(
            Tracker(RIG, MARKERS, TrackerConfig(continuity=False)), poses, hidden, frames
        )
        without += out
    frac = with_prior.count("id") / len(with_prior)
    frac0 = without.count("id") / len(without)
    print(f"sequences, 1 LED hidden + 3 strays: continuity {frac:.4f}, frame by frame {frac0:.4f}")
    assert with_prior.count("wrong") == 0 and without.count("wrong") == 0
    assert frac >= 0.98
    assert frac0 < 0.9  # the views that need the prior are really there
    assert worst < 2e-3  # the poses are accurate, not just the right marker


def _single_l(pose, hide=(), t=0.0, cam=None):
    L = MARKERS[1]
    cam = cam or SimulatedStereoCamera(RIG, seed=8)
    occ = np.zeros(5, dtype=bool)
    occ[list(hide)] = True
    normals = np.repeat((pose[:3, :3] @ L.normal)[None], 5, axis=0)
    return cam.render(se3.apply(pose, L.leds), normals, occ, timestamp=t)


def test_reappearing_marker_needs_an_unambiguous_view():
    """Only the L in view.  Without its top LED it is an L-tetromino, also a T or a Seven with
    one LED hidden: resolved by the L's prior, but after the L was lost longer than
    ``prior_max_age_s`` (or after a jump beyond the motion bound, or a reset) it is
    ambiguous until a full view identifies it again."""
    cam = SimulatedStereoCamera(RIG, seed=8)
    base = se3.make_transform(FACING, (0.02, 0.0, 0.5))

    def pose(k):  # slow drift, 1 mm and 0.2° per frame
        drift = se3.from_rotvec([0.0, 0.0, np.radians(0.2 * k)])
        drift[:3, 3] = (0.001 * k, 0.0, 0.0)
        return base @ drift

    tr = Tracker(RIG, MARKERS)
    status = {}
    plan = [(k, ()) for k in range(5)] + [(k, (0,)) for k in range(5, 10)]  # full, tetromino
    plan += [(k, None) for k in range(10, 40)]  # lost for 30 frames = 0.63 s
    plan += [(k, (0,)) for k in range(40, 44)] + [(44, ())] + [(k, (0,)) for k in range(45, 48)]
    for k, hide in plan:
        t = k / 48.0
        if hide is None:
            frame = cam.render(np.zeros((0, 3)), timestamp=t)
        else:
            frame = _single_l(pose(k), hide, t, cam)
        mp = tr.process(frame).markers["L"]
        status[k] = mp.status
        if mp.has_pose:
            assert np.linalg.norm(mp.T_cam_marker[:3, 3] - pose(k)[:3, 3]) < 1e-3
    assert all(status[k] is MarkerStatus.OK for k in range(5))
    assert all(status[k] is MarkerStatus.PARTIAL for k in range(5, 10))  # by the prior
    assert all(status[k] is MarkerStatus.MISSING for k in range(10, 40))
    assert all(status[k] is MarkerStatus.AMBIGUOUS for k in range(40, 44))  # prior expired
    assert status[44] is MarkerStatus.OK
    assert all(status[k] is MarkerStatus.PARTIAL for k in range(45, 48))
    # lost briefly: the prior still holds
    tr.process(cam.render(np.zeros((0, 3)), timestamp=50 / 48.0))
    assert tr.process(_single_l(pose(52), (0,), 52 / 48.0, cam)).markers["L"].has_pose
    # a jump of 10 cm in one frame is beyond the motion bound
    far = se3.make_transform(np.eye(3), (-0.1, 0.0, 0.0)) @ pose(53)
    assert tr.process(_single_l(far, (0,), 53 / 48.0, cam)).markers["L"].status is (
        MarkerStatus.AMBIGUOUS
    )
    # time running backwards (a new sequence) and reset() drop the priors
    tr.process(_single_l(pose(54), (), 54 / 48.0, cam))
    assert set(tr.priors(55 / 48.0)) == {"L"}
    assert tr.process(_single_l(pose(54), (0,), 0.0, cam)).markers["L"].status is (
        MarkerStatus.AMBIGUOUS
    )
    tr.process(_single_l(pose(54), (), 1 / 48.0, cam))
    tr.reset()
    assert tr.priors(2 / 48.0) == {}
    assert tr.process(_single_l(pose(54), (0,), 2 / 48.0, cam)).markers["L"].status is (
        MarkerStatus.AMBIGUOUS
    )
    # continuity off: never resolved by a prior
    off = Tracker(RIG, MARKERS, TrackerConfig(continuity=False))
    off.process(_single_l(pose(0), (), 0.0, cam))
    assert off.process(_single_l(pose(1), (0,), 1 / 48.0, cam)).markers["L"].status is (
        MarkerStatus.AMBIGUOUS
    )


def test_two_leds_on_one_image_row_keep_their_matches():
    """An L turned 45° about the vertical: its foot and corner LEDs (20 mm apart) share an
    image row.  With 0.1 px centroid noise per image the epipolar cost cannot order them,
    the disparity continuity must: at the tracker's ``continuity_rel`` the noise swaps the
    pair (a ghost pair 12 % off in disparity, the marker lost) at least 5× less often than at
    the matcher's generic 0.15."""
    from navigation.vision.stereo import match_and_triangulate

    L = default_markers()[1]
    R = Rotation.from_euler("y", math.radians(45.0)).as_matrix() @ np.diag([1.0, -1.0, -1.0])

    def rows(y: float) -> np.ndarray:
        pl = RIG.project(se3.apply(se3.make_transform(R, [0.0, y, 0.55]), L.leds))[0]
        return RIG.rectify_pixels(pl, "left")[:, 1]

    ys = np.linspace(-0.03, 0.03, 601)
    y = ys[int(np.argmin([abs(rows(v)[3] - rows(v)[4]) for v in ys]))]
    assert abs(rows(y)[3] - rows(y)[4]) < 0.02  # the same row
    pl, pr = RIG.project(se3.apply(se3.make_transform(R, [0.0, y, 0.55]), L.leds))
    rng = np.random.default_rng(9)
    swaps = {}
    for rel in (TrackerConfig().continuity_rel, 0.15):
        n = 0
        for _ in range(3000):
            sp = match_and_triangulate(
                RIG, pl + rng.normal(0, 0.1, pl.shape), pr + rng.normal(0, 0.1, pr.shape),
                continuity_rel=rel,
            )  # fmt: skip
            n += not np.array_equal(sp.left_index, sp.right_index)
        swaps[rel] = n
    print(f"swapped matches in 3000 noisy pairs: {swaps}")
    assert swaps[0.15] >= 10 and swaps[TrackerConfig().continuity_rel] * 5 <= swaps[0.15]
