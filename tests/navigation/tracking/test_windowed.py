"""The tracker's tracking mode: windows around the predicted LEDs, full search on loss."""

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from navigation.markers.geometry import default_markers
from navigation.markers.pose import MarkerStatus
from navigation.sim.bench_tracking import make_scenes, make_sequences, render
from navigation.sim.camera import SimCameraConfig, SimulatedStereoCamera
from navigation.tracking.tracker import Tracker, TrackerConfig
from navigation.tracking.windowed import WindowConfig, predict_poses
from navigation.vision.camera import bumblebee2
from planning import se3
from planning.errors import InputError

RIG = bumblebee2()
MARKERS = default_markers()
FULL = TrackerConfig(windows=WindowConfig(enabled=False))


def _cam(seed):
    return SimulatedStereoCamera(RIG, SimCameraConfig(centroid_noise_px=0.1), seed=seed)


def _frame(cam, poses, k, shown=None, **kw):
    """Frame ``k`` (48 Hz) of the markers at ``poses``; ``shown`` the markers rendered."""
    shown = range(len(MARKERS)) if shown is None else shown
    leds = np.vstack([MARKERS[j].leds @ poses[j][:3, :3].T + poses[j][:3, 3] for j in shown])
    normals = np.vstack(
        [
            np.repeat((poses[j][:3, :3] @ MARKERS[j].normal)[None], MARKERS[j].n_leds, 0)
            for j in shown
        ]
    )
    return cam.render(leds, normals, timestamp=k / 48.0, **kw)


def _moving(n, v=(0.03, -0.02, 0.01), w_deg=(0.0, 0.0, 20.0), seed=3):
    """``n`` frames of the three markers moving at constant velocity ``v`` [m/s] and
    angular velocity ``w_deg`` [°/s] from a seeded scene."""
    start = make_scenes(RIG, MARKERS, 1, seed=seed)[0]
    out = []
    for k in range(n):
        dt = k / 48.0
        step = Rotation.from_rotvec(np.radians(w_deg) * dt).as_matrix()
        poses = []
        for T0 in start:
            T = T0.copy()
            T[:3, :3] = step @ T0[:3, :3]
            T[:3, 3] = T0[:3, 3] + np.asarray(v) * dt
            poses.append(T)
        out.append(poses)
    return out


def test_predict_poses_constant_velocity():
    """Two poses at 48 Hz turning 2° per frame about a tilted axis and moving 1 mm: the
    prediction one frame (and half a frame) ahead is the next pose of that motion."""
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    R0 = Rotation.from_rotvec([0.2, 0.1, -0.3]).as_matrix()
    step = Rotation.from_rotvec(axis * np.radians(2.0)).as_matrix()
    T_prev, T_last = np.eye(4), np.eye(4)
    T_prev[:3, :3], T_prev[:3, 3] = R0, [0.01, 0.02, 0.5]
    T_last[:3, :3], T_last[:3, 3] = step @ R0, [0.011, 0.02, 0.5]
    dt = 1 / 48
    for ahead in (1.0, 0.5):
        T = predict_poses(
            T_last[None], np.array([dt]), T_prev[None], np.array([0.0]), dt + ahead * dt
        )[0]
        want = Rotation.from_rotvec(axis * np.radians(2.0 * ahead)).as_matrix() @ step @ R0
        assert np.degrees(se3.rotation_distance(T, _pose(want))) < 1e-3
        np.testing.assert_allclose(T[:3, 3], [0.011 + 0.001 * ahead, 0.02, 0.5], atol=1e-12)
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)  # a rotation
    # no earlier pose (NaN time): the last pose is kept
    T = predict_poses(T_last[None], np.array([dt]), T_prev[None], np.array([np.nan]), 2 * dt)[0]
    np.testing.assert_array_equal(T, T_last)


def _pose(R):
    T = np.eye(4)
    T[:3, :3] = R
    return T


def test_windows_follow_a_moving_marker():
    """Markers moving at 45 mm/s and 20°/s: after two frames every frame is tracked in
    windows (but the periodic search), each true LED image lies inside a window, the
    windows cover a part of the image, and the poses are the full search's (float rounding)."""
    cam, poses = _cam(1), _moving(26)
    frames = [_frame(cam, p, k) for k, p in enumerate(poses)]
    win, full = Tracker(RIG, MARKERS), Tracker(RIG, MARKERS, FULL)
    every = win.config.windows.full_every
    W, H = RIG.left.image_size
    for k, (f, truth) in enumerate(zip(frames, poses)):
        a, b = win.process(f), full.process(f)
        periodic = k > 0 and k % every == 0
        assert (a.windows is None) == (k == 0 or periodic), k
        for name, T in zip(a.markers, truth):
            pa, pb = a.markers[name], b.markers[name]
            assert pa.status is pb.status is MarkerStatus.OK
            assert np.linalg.norm(pa.T_cam_marker[:3, 3] - T[:3, 3]) < 1e-3
            assert pa.leds_used == pb.leds_used
            np.testing.assert_allclose(pa.T_cam_marker, pb.T_cam_marker, rtol=0, atol=1e-9)
        if a.windows is None:
            continue
        area = sum((x1 - x0) * (y1 - y0) for side in a.windows for x0, y0, x1, y1 in side)
        assert area < 0.35 * 2 * W * H  # 0.35–0.75 m: per marker its box + ≈ 25–40 px
        leds = np.vstack([m.leds @ T[:3, :3].T + T[:3, 3] for m, T in zip(MARKERS, truth)])
        for side, px in zip(a.windows, RIG.project(leds)):
            inside = np.zeros(len(px), bool)
            for x0, y0, x1, y1 in side:
                inside |= (px[:, 0] >= x0) & (px[:, 0] < x1) & (px[:, 1] >= y0) & (px[:, 1] < y1)
            assert inside.all(), k


def test_windowed_sequences_match_the_full_search():
    """The bench's live sequences (a hand's motion, jumps between sequences): most frames
    tracked in windows, the same statuses as the full search and, on the same LEDs, the
    same poses and fit RMS to float rounding (the same centroids, SVD fit and refit)."""
    seqs = make_sequences(RIG, MARKERS, 96, seed=2)
    frames = render(_cam(2), MARKERS, seqs, stray=3)
    win, full = Tracker(RIG, MARKERS), Tracker(RIG, MARKERS, FULL)
    n_win = same = total = n_same_leds = 0
    for f in frames:
        a, b = win.process(f), full.process(f)
        n_win += a.windows is not None
        for name, pa in a.markers.items():
            pb = b.markers[name]
            total += 1
            same += pa.status is pb.status
            if pa.has_pose and pb.has_pose and pa.leds_used == pb.leds_used:
                np.testing.assert_allclose(pa.T_cam_marker, pb.T_cam_marker, rtol=0, atol=1e-9)
                assert pa.rms == pytest.approx(pb.rms, rel=1e-9)
                n_same_leds += 1
    assert n_win >= 0.8 * len(frames)
    assert same >= 0.99 * total and n_same_leds >= 0.98 * total


def test_a_lost_marker_triggers_the_full_search_and_is_reacquired():
    """The L hidden for 3 frames: the frame it vanishes is searched in full (it is
    reported missing, the others tracked), and it is found again the frame it returns."""
    cam, poses = _cam(4), _moving(14)
    trk = Tracker(RIG, MARKERS)
    for k in range(6):
        trk.process(_frame(cam, poses[k], k))
    for k in (6, 7, 8):
        res = trk.process(_frame(cam, poses[k], k, shown=(0, 2)))
        assert res.windows is None, k  # a tracked marker lost: the full frame
        assert res.markers["L"].status is MarkerStatus.MISSING
        assert res.markers["T"].has_pose and res.markers["Seven"].has_pose
    res = trk.process(_frame(cam, poses[9], 9))
    L = res.markers["L"]
    assert L.status is MarkerStatus.OK
    assert np.linalg.norm(L.T_cam_marker[:3, 3] - poses[9][1][:3, 3]) < 1e-3
    res = trk.process(_frame(cam, poses[10], 10))
    assert res.windows is not None and res.markers["L"].status is MarkerStatus.OK


def test_the_full_search_after_a_loss_looks_only_for_the_rest(monkeypatch):
    """The L hidden (a loss) and the periodic search: the markers found in their windows
    keep their windowed poses — the full search's, on the same LEDs — and only the others
    are looked for in the full frame, among the spots the found markers did not use; the
    result's points and indices are the full frame's (each posed LED's point where the
    LED is, its spots those of the full frame's blobs at its images)."""
    cam, poses = _cam(4), _moving(20)
    trk, full = Tracker(RIG, MARKERS), Tracker(RIG, MARKERS, FULL)
    skips = []
    real = trk.identifier.run

    def run(points, t=0.0, **kw):
        skips.append(tuple(kw.get("skip", ())))
        return real(points, t, **kw)

    monkeypatch.setattr(trk.identifier, "run", run)
    periodic = 6 + trk.config.windows.full_every  # counted from the loss's full search
    stray = np.array([[0.0, 0.0, 0.45]])  # a reflective point far from the markers
    for k in range(periodic + 1):
        shown = (0, 2) if k == 6 else None
        f = _frame(cam, poses[k], k, shown, stray_points_cam=stray)
        skips.clear()
        res, ref = trk.process(f), full.process(f)
        if k not in (0, 6, periodic):
            assert res.windows is not None and skips == [], k
            continue
        assert res.windows is None, k
        # the first frame: everything; then the markers found in windows are skipped
        assert skips == [{0: (), 6: (0, 2), periodic: (0, 1, 2)}[k]], k
        for m, T in zip(MARKERS, poses[k]):
            mp, mq = res.markers[m.name], ref.markers[m.name]
            assert mp.status is mq.status, (k, m.name)
            if not mp.has_pose:
                assert k == 6 and m.name == "L"
                continue
            assert mp.leds_used == mq.leds_used
            np.testing.assert_allclose(mp.T_cam_marker, mq.T_cam_marker, rtol=0, atol=1e-9)
            idx = list(res.point_index[m.name])
            truth = m.leds[list(mp.leds_used)] @ T[:3, :3].T + T[:3, 3]
            assert np.abs(res.points.points[idx] - truth).max() < 3e-3
            spot_index = (res.points.left_index, res.points.right_index)
            for side, which, px in zip(res.blobs, spot_index, RIG.project(truth)):
                assert np.abs(side.centroids[which[idx]] - px).max() < 1.0
        n_free = ref.points.count - sum(len(i) for i in ref.point_index.values())
        assert len(res.unassigned_points()) == n_free >= 1  # the stray, seen as in full


def test_a_jump_is_not_taken_for_a_velocity():
    """The markers tracked in one scene, then a jump to another (a new sequence within
    ``prior_max_age_s``, as the bench's): the frame of the jump is searched in full, and
    the next frame is tracked in windows — the re-acquired pose, beyond the motion bound
    of the one before it, starts without a velocity instead of predicting the jump again
    (which put the windows a whole jump away and searched that frame in full too)."""
    a, b = make_scenes(RIG, MARKERS, 2, seed=11)
    step = np.eye(4)
    step[:3, 3] = (0.0005, -0.0003, 0.0002)  # 0.6 mm per frame: 30 mm/s
    cam = _cam(11)
    trk = Tracker(RIG, MARKERS)
    for k in range(4):
        res = trk.process(_frame(cam, [step @ T for T in a], k))
        a = [step @ T for T in a]
    assert res.windows is not None
    res = trk.process(_frame(cam, b, 4))
    assert res.windows is None  # the jump: a loss, the full search finds them again
    assert all(res.markers[m.name].status is MarkerStatus.OK for m in MARKERS)
    for k in (5, 6, 7):
        b = [step @ T for T in b]
        res = trk.process(_frame(cam, b, k))
        assert res.windows is not None, k
        for m, T in zip(MARKERS, b):
            mp = res.markers[m.name]
            assert mp.status is MarkerStatus.OK, (k, m.name)
            assert np.linalg.norm(mp.T_cam_marker[:3, 3] - T[:3, 3]) < 1e-3


def test_a_marker_whose_spots_fail_in_its_windows_is_missing_without_a_full_search(
    monkeypatch,
):
    """The L's LEDs paired in its windows but its fit failing the gates (as a stray merged
    with its spots would make it): it is reported missing in windows — the full frame has
    the same spots — the others tracked; when its fit passes again, it is found again.
    The L hidden instead (its LEDs not paired) still sends the frame to the full search."""
    import navigation.tracking.windowed as windowed

    real = windowed.gates
    failing = {"on": False}

    def gates(icfg, tab, f, meas, used, count, T_last, age):
        ok, chi2 = real(icfg, tab, f, meas, used, count, T_last, age)
        if failing["on"]:
            ok[1] = False  # the L (the tracked set is T, L, Seven)
        return ok, chi2

    monkeypatch.setattr(windowed, "gates", gates)
    cam, poses = _cam(7), _moving(10)
    trk = Tracker(RIG, MARKERS)
    for k in range(6):
        assert trk.process(_frame(cam, poses[k], k)).markers["L"].has_pose
    failing["on"] = True
    res = trk.process(_frame(cam, poses[6], 6))
    assert res.windows is not None
    assert res.markers["L"].status is MarkerStatus.MISSING
    assert res.markers["T"].status is MarkerStatus.OK
    assert res.markers["Seven"].status is MarkerStatus.OK
    assert res.point_index["L"] == ()
    failing["on"] = False
    res = trk.process(_frame(cam, poses[7], 7))
    assert res.windows is not None and res.markers["L"].status is MarkerStatus.OK
    res = trk.process(_frame(cam, poses[8], 8, shown=(0, 2)))
    assert res.windows is None and res.markers["L"].status is MarkerStatus.MISSING


def test_new_markers_and_strays_are_seen_at_the_periodic_full_search():
    """A marker hidden longer than ``max_age_s`` is no longer looked for in windows: the
    others are tracked in windows, and it and a fixed stray reflection are seen only at the
    periodic full search (every ``full_every`` frames)."""
    every = 6
    cfg = TrackerConfig(windows=WindowConfig(full_every=every))
    cam, poses = _cam(6), _moving(30)
    trk = Tracker(RIG, MARKERS, cfg)
    stray = np.array([[0.0, 0.0, 0.45]])  # a reflective point far from the markers
    hidden = range(2, 12)  # 10 frames (0.21 s > max_age_s 0.1 s)
    kinds, found = [], []
    for k, p in enumerate(poses):
        shown = (0, 2) if k in hidden else None
        res = trk.process(_frame(cam, p, k, shown, stray_points_cam=stray))
        full = res.windows is None
        kinds.append(full)
        strays_seen = len(res.unassigned_points()) > 0
        assert strays_seen == full, k  # the stray outside the windows: full searches only
        if k >= 12 and full:
            assert res.markers["L"].status is MarkerStatus.OK, k
        found.append(res.markers["L"].has_pose)
    # L came back at frame 12, was found at the first periodic search after it, then tracked
    first_full_after = next(k for k in range(12, 30) if kinds[k])
    assert first_full_after - 12 < every
    assert not any(found[12:first_full_after]) and all(found[first_full_after:])
    assert not all(kinds[2:12])  # while L was gone (and lost), T and Seven ran in windows


def test_windows_off_and_config_errors():
    trk = Tracker(RIG, MARKERS, FULL)
    cam, poses = _cam(7), _moving(4)
    assert all(trk.process(_frame(cam, p, k)).windows is None for k, p in enumerate(poses))
    assert Tracker(RIG, MARKERS, dataclasses.replace(FULL, windows=WindowConfig())).windowed
    assert Tracker(RIG, MARKERS, TrackerConfig(continuity=False)).windowed is None
    with pytest.raises(InputError, match="full_every"):
        WindowConfig(full_every=0)
    with pytest.raises(InputError, match="speed_m_s"):
        WindowConfig(speed_m_s=-1.0)
    with pytest.raises(InputError, match="match_px"):
        WindowConfig(match_px=0.0)
    with pytest.raises(InputError, match=r"TrackerConfig\.windows"):
        TrackerConfig(windows=True)


@pytest.mark.parametrize("turn_deg", [25.0, 60.0, 180.0])
def test_a_wrong_prediction_falls_back_to_the_full_search(turn_deg):
    """The L's last two poses replaced by the same poses turned about its LED normal: the
    windows' prediction puts its LEDs on each other's spots or off them, so its spots do
    not pair as the L's (the association's shift and epipolar tests) — a loss: the same
    frame is searched in full, which finds the L at its true pose.  It is never reported
    at a wrong pose, it is tracked in windows again afterwards, and the other markers
    stay tracked throughout."""
    cam, poses = _cam(8), _moving(24)
    trk = Tracker(RIG, MARKERS)
    for k in range(6):
        assert trk.process(_frame(cam, poses[k], k)).markers["L"].has_pose
    turn = np.eye(4)
    turn[:3, :3] = Rotation.from_rotvec(np.radians(turn_deg) * MARKERS[1].normal).as_matrix()
    for memory in (trk._last, trk._prev):
        T, t = memory["L"]
        memory["L"] = (T @ turn, t)
    kinds = []
    for k in range(6, 6 + trk.config.windows.full_every):
        res = trk.process(_frame(cam, poses[k], k))
        L = res.markers["L"]
        kinds.append(res.windows is None)
        if L.has_pose:
            T = poses[k][1]
            err = L.T_cam_marker[:3, :3] @ MARKERS[1].leds.T - T[:3, :3] @ MARKERS[1].leds.T
            err += (L.T_cam_marker[:3, 3] - T[:3, 3])[:, None]
            assert np.abs(err).max() < 1e-3, k  # every LED where it is: the right pose
        assert L.status is MarkerStatus.OK, k
        assert res.markers["T"].has_pose and res.markers["Seven"].has_pose, k
    assert kinds[0]  # the frame of the wrong prediction: searched in full
    assert not any(kinds[2:])  # then (once the velocity is clean) tracked in windows


def _merge_strays(frame, leds_px, shift_px=4):
    """``frame`` with a stray spot merged into the spot of each (side, pixel) in
    ``leds_px``: the spot's own patch copied ``shift_px`` rows away (across the epipolar
    lines), so the merged centroid moves by about half that in one image only."""
    images = [frame.left.copy(), frame.right.copy()]
    for side, (u, v) in leds_px:
        img = images[side]
        r, c, h = round(float(v)), round(float(u)), 7
        patch = img[r - h : r + h + 1, c - h : c + h + 1].copy()
        dst = img[r - h + shift_px : r + h + 1 + shift_px, c - h : c + h + 1]
        np.maximum(dst, patch, out=dst)
    return dataclasses.replace(frame, left=images[0], right=images[1])


def _l_spots_merged(poses_k):
    """The L's LEDs 0 and 1 in the left image and 2 in the right, each with a stray merged
    into its spot: 3 of its 5 pairs fail the epipolar test, 2 are left (fewer than 3)."""
    T = poses_k[1]
    left, right = RIG.project(MARKERS[1].leds @ T[:3, :3].T + T[:3, 3])
    return [(0, left[0]), (0, left[1]), (1, right[2])]


def test_a_marker_whose_pairs_fail_in_its_windows_is_missing_without_a_full_search():
    """Strays merged into three of the L's spots (one image each: their pairs fail the
    epipolar tolerance, two pairs left): with every marker tracked, the L — its LEDs all
    given a spot in both images in its windows — is reported missing in windows (the full
    frame has the same spots), the others tracked at their poses; the full-path tracker
    does not find the L either; the next clean frame finds it again in windows."""
    cam, poses = _cam(7), _moving(10)
    trk, full = Tracker(RIG, MARKERS), Tracker(RIG, MARKERS, FULL)
    for k in range(6):
        assert trk.process(_frame(cam, poses[k], k)).markers["L"].has_pose
    f = _merge_strays(_frame(cam, poses[6], 6), _l_spots_merged(poses[6]))
    res, ref = trk.process(f), full.process(f)
    assert res.windows is not None
    assert res.markers["L"].status is MarkerStatus.MISSING
    assert not ref.markers["L"].has_pose  # the full search cannot pose it either
    for name, T in (("T", poses[6][0]), ("Seven", poses[6][2])):
        assert res.markers[name].status is MarkerStatus.OK
        assert np.linalg.norm(res.markers[name].T_cam_marker[:3, 3] - T[:3, 3]) < 1e-3
    res = trk.process(_frame(cam, poses[7], 7))
    assert res.windows is not None and res.markers["L"].status is MarkerStatus.OK


def test_failed_pairs_still_search_the_full_frame_while_a_marker_is_not_tracked():
    """The same merged strays while the Seven is hidden longer than ``max_age_s`` (not
    tracked, for a full search to acquire): the L's failed pairs are a loss, as before —
    the frame is searched in full, and the Seven, shown again, is acquired there."""
    cfg = TrackerConfig(windows=WindowConfig(full_every=100))
    cam, poses = _cam(7), _moving(16)
    trk = Tracker(RIG, MARKERS, cfg)
    for k in range(14):
        shown = (0, 1) if k >= 4 else None  # the Seven hidden from frame 4 (> 0.1 s)
        res = trk.process(_frame(cam, poses[k], k, shown))
    assert res.windows is not None and not res.markers["Seven"].has_pose
    f = _merge_strays(_frame(cam, poses[14], 14), _l_spots_merged(poses[14]))
    res = trk.process(f)
    assert res.windows is None
    assert res.markers["L"].status is MarkerStatus.MISSING
    for name, T in (("T", poses[14][0]), ("Seven", poses[14][2])):
        assert res.markers[name].has_pose, name
        assert np.linalg.norm(res.markers[name].T_cam_marker[:3, 3] - T[:3, 3]) < 1e-3


def test_a_windowed_spot_missing_from_the_full_frame_takes_the_plain_full_path(monkeypatch):
    """At a loss, a windowed LED whose spot is not among the full frame's (a spot cut by a
    window's edge: index −1) would leave its full-frame point free to be claimed again: the
    frame then takes the plain full path — every marker searched, as the full tracker does."""
    import navigation.tracking.tracker as tracker_mod

    cam, poses = _cam(4), _moving(8)
    trk, full = Tracker(RIG, MARKERS), Tracker(RIG, MARKERS, FULL)
    real_split = tracker_mod.split_points

    def split(*args):
        s = real_split(*args)
        spot_left = s.spot_left.copy()
        spot_left[0] = -1
        return s._replace(spot_left=spot_left)

    skips = []
    real = trk.identifier.run

    def run(points, t=0.0, **kw):
        skips.append(tuple(kw.get("skip", ())))
        return real(points, t, **kw)

    monkeypatch.setattr(tracker_mod, "split_points", split)
    monkeypatch.setattr(trk.identifier, "run", run)
    for k in range(7):
        shown = (0, 2) if k == 6 else None  # the L hidden at frame 6: a loss
        f = _frame(cam, poses[k], k, shown)
        skips.clear()
        res, ref = trk.process(f), full.process(f)
    assert res.windows is None and skips == [()]  # nothing skipped: the plain full path
    for m in MARKERS:
        mp, mq = res.markers[m.name], ref.markers[m.name]
        assert mp.status is mq.status and mp.has_pose == (m.name != "L")
        if mp.has_pose:
            np.testing.assert_allclose(mp.T_cam_marker, mq.T_cam_marker, rtol=0, atol=1e-9)
