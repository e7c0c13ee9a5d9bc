"""The tracked axis from rendered images: camera at 60 Hz with latency, calibrated chain, ages,
stale on occlusion, injected depth noise; and the loop camera's centroid noise."""

import itertools
import math

import numpy as np
import pytest

from navigation.markers.geometry import default_markers
from navigation.sim.freehand import Occlusion
from planning import se3
from planning.errors import InputError
from robot.model import RobotModel
from robot.sim.camera import LoopCamera, MarkerScene
from robot.sim.scene import RobotScene
from robot.tracked_axis import ChainCalibration, TrackedAxis, TrackingConfig


def calib(scene, T_jaw_path_offset=None):
    T_ct_path = scene.phantom.plan.implant().T_ct_path
    return ChainCalibration(scene.T_flange_tool, scene.T_base_cam, scene.T_ct_patient, T_ct_path)


def run(scene, tracked, model, seconds):
    w = scene.world
    ests = []
    for _ in range(round(seconds / w.dt)):
        js = w.joint_state()
        model.update(js.q)
        ests.append((js.t, tracked.estimate(js.t, js.q)))
        w.step()
    return ests


def test_the_tracked_axis_converges_on_the_true_axis_with_fresh_ages():
    model = RobotModel()
    with RobotScene(seed=2) as scene:
        tr = TrackedAxis(scene.feed, model, calib(scene), patient_point=scene.patient_centroid)
        ests = run(scene, tr, model, 2.0)
        T_true = scene.T_base_ct() @ scene.phantom.plan.implant().T_ct_path
        _, est = ests[-1]
        e = se3.invert(T_true) @ est.T_base_path
        assert np.linalg.norm(e[:3, 3]) < 0.15e-3
        assert se3.angle_between(e[:3, 2], (0, 0, 1)) < math.radians(0.2)
        # 60 Hz with 20 ms latency: ages between 20 and ~37 ms once running
        ages = np.array([[x.tool_age, x.patient_age] for _, x in ests[200:]])
        assert ages.min() >= 0.02 - 1e-9 and ages.max() <= 0.02 + 1 / 60 + 1.5e-3
        assert tr.frames == pytest.approx(60 * 2.0, abs=2)
        # before the first frame arrives: no axis, infinite patient age
        assert ests[0][1].patient_age == math.inf


def test_an_occluded_marker_ages_and_the_estimate_freezes():
    model = RobotModel()
    occ = [Occlusion(1.0, 1.5, "patient")]
    with RobotScene(seed=3, occlusions=occ) as scene:
        tr = TrackedAxis(scene.feed, model, calib(scene), patient_point=scene.patient_centroid)
        ests = dict(run(scene, tr, model, 1.8))
    ages = {t: e.patient_age for t, e in ests.items()}
    t_last = max(t for t in ests if t < 1.0 and abs((t * 60) - round(t * 60)) < 0.04)
    at = min(ests, key=lambda t: abs(t - 1.4))
    assert ages[at] > 0.3  # nothing new since before 1.0 s
    assert ests[at].tool_age < 0.04  # the tool is still tracked
    assert t_last < 1.0
    late = min(ests, key=lambda t: abs(t - 1.75))
    assert ages[late] < 0.04  # recovered after the occlusion


def test_injected_depth_noise_reaches_the_depth_estimate():
    model = RobotModel()
    with RobotScene(seed=4) as scene:
        tr = TrackedAxis(
            scene.feed, model, calib(scene), TrackingConfig(depth_noise=1e-4),
            patient_point=scene.patient_centroid, seed=1,
        )  # fmt: skip
        ests = run(scene, tr, model, 1.0)
    d = np.array([e.depth_estimate for _, e in ests[100:]])
    assert d.std() > 0.5e-4  # σ 0.1 mm, new every frame
    with pytest.raises(InputError, match="depth_noise"):
        TrackingConfig(depth_noise=-1.0)


def test_loop_camera_centroid_noise_gives_the_expected_depth_noise():
    """0.1 px per camera per LED: a marker at 0.6 m has ≈ √2·Z²·σ/(f·B)/√5 depth noise of
    its LED centroid."""
    from navigation.tracking.tracker import Tracker
    from navigation.vision.camera import bumblebee2

    rig = bumblebee2()
    m = {g.name: g for g in default_markers()}["L"]
    cam = LoopCamera(rig, seed=0, centroid_noise_px=0.1)
    scene = MarkerScene(cam, {"patient": m})
    tr = Tracker(rig, [m])
    T = se3.frame_from_z((0.0, 0.5, -0.85), (0.0, 0.0, 0.6))
    cs = []
    for k in range(150):
        res = tr.process(scene.render({"patient": T}, k / 60))
        P = res.markers["L"]
        assert P.has_pose
        cs.append((P.T_cam_marker[:3, :3] @ m.leds.mean(0) + P.T_cam_marker[:3, 3])[2])
    expected = math.sqrt(2) * 0.6**2 * 0.1 / (rig.left.fx * rig.baseline) / math.sqrt(5)
    assert np.std(cs) == pytest.approx(expected, rel=0.3)
    with pytest.raises(InputError, match="centroid_noise_px"):
        LoopCamera(rig, centroid_noise_px=-1)


def test_a_missed_frame_is_overdue_at_once_and_the_axis_settles_afresh_after_a_gap():
    """A 0.6 s occlusion of both markers (longer than the filter's gap: it restarts on two
    frames): the first frame without them is overdue (one frame after the last good one,
    not at the stale time); the consistent-frame count drops to 0 and climbs again only
    frame by frame once the markers are back; a frame late by more than a period is overdue
    too."""
    model = RobotModel()
    occ = [Occlusion(1.0, 1.6, "patient"), Occlusion(1.0, 1.6, "tool")]
    with RobotScene(seed=3, occlusions=occ) as scene:
        tr = TrackedAxis(scene.feed, model, calib(scene), patient_point=scene.patient_centroid)
        ests = run(scene, tr, model, 2.2)
    before = [e for t, e in ests if 0.8 < t < 1.0]
    assert not any(e.overdue for e in before) and before[-1].settled_frames > 10
    t_over = next(t for t, e in ests if e.overdue)
    assert 1.0 + 0.02 - 2e-3 <= t_over <= 1.0 + 1 / 60 + 0.02 + 2e-3  # the first missed frame
    t_stale = next(t for t, e in ests if t > 1.0 and e.patient_age > 0.0583)
    assert t_stale - t_over > 0.015  # a frame ahead of the stale time
    during = [e.settled_frames for t, e in ests if 1.05 < t < 1.62]
    assert max(during) == 0
    after = [(t, e.settled_frames) for t, e in ests if t > 1.62]
    n = [s for _, s in after]
    assert n[-1] >= 6 and all(b - a in (0, 1) or b == 0 for a, b in itertools.pairwise(n))
    # late: a period + twice the stated jitter (5 ms) + the margin (5 ms) after the delivery
    late = 1 / 60 + 2 * tr.config.stated_jitter + tr.config.overdue_margin
    t_del = tr._last_delivery
    assert not tr.overdue(ests[-1][0]) and t_del <= ests[-1][0]
    assert not tr.overdue(t_del + late - 1e-4) and tr.overdue(t_del + late + 1e-4)


def test_the_camera_re_registers_from_frames_of_the_arm_at_rest():
    """A bumped camera re-registered from still frames (the hand-eye T_flange_tool, no arm
    motion): its pose in base within 0.15° of the TRUE bumped one and, where it matters, at
    the tool marker (the chain is anchored there), within 0.15 mm; the patient filter
    restarts (the axis must settle afresh)."""
    model = RobotModel()
    with RobotScene(seed=4) as scene:
        tr = TrackedAxis(scene.feed, model, calib(scene), patient_point=scene.patient_centroid)
        run(scene, tr, model, 0.3)
        T_bumped = scene.T_base_cam @ se3.from_rotvec(np.array([0.0, 0.01, 0.0]))
        T_bumped[:3, 3] += (0.002, -0.001, 0.0)
        scene.feed.T_cam_base = se3.invert(T_bumped)
        frames, seen = [], tr.frames
        w = scene.world
        for _ in range(600):
            js = w.joint_state()
            model.update(js.q)
            tr.estimate(js.t, js.q)
            if tr.frames != seen:
                seen = tr.frames
                frames.append(tr.last_frame)
            w.step()
        T = tr.camera_from_frames(frames[-30:])
        p = np.append(frames[-1].poses["tool"].T_cam_marker[:3, 3], 1.0)  # the marker in cam
        assert np.linalg.norm((T @ p - T_bumped @ p)[:3]) < 0.15e-3
        assert se3.rotation_distance(T, T_bumped) < math.radians(0.15)
        tr.reregister_camera(T)
        assert tr.settled_frames == 0 and not tr.patient.initialized
        assert tr.camera_monitor.ok and np.allclose(tr.T_base_cam, T)
        with pytest.raises(InputError, match="frames"):
            tr.camera_from_frames([])


def test_the_online_camera_estimate_holds_while_camera_hold_is_set():
    """A hand-eye T_base_cam 0.5 mm off: tool frames pull the online estimate toward the
    TRUE camera, except while ``camera_hold`` is set (the drill loaded in bone), when it stays
    exactly where it was — and the camera monitor still checks those frames."""
    model = RobotModel()
    with RobotScene(seed=5) as scene:
        c = calib(scene)
        T_off = c.T_base_cam.copy()
        T_off[:3, 3] += (5e-4, 0.0, 0.0)
        tr = TrackedAxis(scene.feed, model, c._replace(T_base_cam=T_off),
                         patient_point=scene.patient_centroid)  # fmt: skip
        tr.camera_hold = True
        run(scene, tr, model, 0.5)
        checked = tr.camera_monitor
        assert tr.frames_with_tool > 15
        np.testing.assert_allclose(tr.T_base_cam, T_off, atol=1e-15)
        tr.camera_hold = False
        run(scene, tr, model, 0.5)
        moved = tr.T_base_cam[:3, 3] - T_off[:3, 3]
        assert moved[0] < -1e-4  # toward the TRUE camera
        assert checked is tr.camera_monitor and checked.ok


class _Tee:
    """A feed that hands every frame it delivers to a second tracked axis too."""

    def __init__(self, feed) -> None:
        self.feed, self.copy = feed, []
        self.period = feed.period

    def poll(self, t, q):
        frames = self.feed.poll(t, q)
        self.copy.extend(frames)
        return frames


class _Relay:
    def __init__(self, tee: _Tee) -> None:
        self.tee, self.period = tee, tee.period

    def poll(self, t, q):
        frames, self.tee.copy = self.tee.copy, []
        return frames


@pytest.mark.parametrize("offset", [0.05, -0.05])
def test_the_clock_offset_is_applied_at_ingestion(offset):
    """A camera stamping ±50 ms off the robot's clock: uncorrected, the ages are off by the
    offset (at +50 ms negative: a stale pose would look fresh); with
    :meth:`TrackedAxis.set_clock_offset`, set mid-run, they are right again (the camera's
    latency and less than a period) and the patient filter and the monitors run on the robot's
    clock — the filter goes on (not restarted, no jerk from the shift)."""
    model = RobotModel()
    with RobotScene(seed=2) as scene:
        scene.feed.clock_offset = offset
        tee = _Tee(scene.feed)
        fixed = TrackedAxis(tee, model, calib(scene), patient_point=scene.patient_centroid)
        raw = TrackedAxis(_Relay(tee), model, calib(scene), patient_point=scene.patient_centroid)
        w, rows = scene.world, []
        for k in range(900):
            if k == 400:
                n0 = fixed.patient.n
                fixed.set_clock_offset(offset)
                assert fixed.clock_offset == offset
            js = w.joint_state()
            model.update(js.q)
            a, b = fixed.estimate(js.t, js.q), raw.estimate(js.t, js.q)
            rows.append((k, a.tool_age, a.patient_age, b.tool_age, b.patient_age, a.moving))
            w.step()
    ok_ages = (0.02 - 1e-9, 0.02 + 1 / 60 + 1.5e-3)  # latency .. latency + a period
    before = np.array([r[1:5] for r in rows if 200 <= r[0] < 400])
    after = np.array([r[1:5] for r in rows if r[0] >= 420])
    for ages in (before, after[:, 2:]):  # uncorrected: off by the offset
        assert ages.min() >= ok_ages[0] - offset and ages.max() <= ok_ages[1] - offset
    assert after[:, :2].min() >= ok_ages[0] and after[:, :2].max() <= ok_ages[1]
    np.testing.assert_allclose(after[:, :2] - after[:, 2:], offset, atol=1e-12)
    assert fixed.patient.n > n0 + 20  # the filter went on
    assert not any(r[5] for r in rows if r[0] >= 400)  # no jerk from the shift
    # the filter and the monitors on the robot's clock: the last exposure's robot time
    t_exp = fixed.last_frame.timestamp - offset
    assert fixed.patient.t == pytest.approx(t_exp, abs=1e-12)
    assert raw.patient.t == pytest.approx(t_exp + offset, abs=1e-12)
    assert fixed.tip_monitor.last.t == pytest.approx(t_exp, abs=1e-12)
    assert fixed.jerk_monitor.last.t == pytest.approx(t_exp, abs=1e-12)
    with pytest.raises(InputError, match="clock_offset"):
        fixed.set_clock_offset(math.nan)
    with pytest.raises(InputError, match="clock_offset"):
        fixed.set_clock_offset(0.5)


def test_overdue_uses_the_stated_jitter_not_the_feeds():
    """The feed's true jitter (a simulator's figure) changes nothing; the stated one does."""
    from types import SimpleNamespace

    model = RobotModel()
    with RobotScene(seed=2) as scene:
        c = calib(scene)
    for true_jitter in (0.0, 0.02):
        feed = SimpleNamespace(period=1 / 60, latency_jitter=true_jitter, poll=lambda t, q: [])
        tr = TrackedAxis(feed, model, c)
        tr._last_delivery = 0.0
        assert not tr.overdue(1 / 60 + 0.015 - 1e-4) and tr.overdue(1 / 60 + 0.015 + 1e-4)
    tr = TrackedAxis(feed, model, c, TrackingConfig(stated_jitter=0.02))
    tr._last_delivery = 0.0
    assert not tr.overdue(1 / 60 + 0.045 - 1e-4) and tr.overdue(1 / 60 + 0.045 + 1e-4)


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("alpha_translation", 0.0),
        ("alpha_translation", math.nan),
        ("alpha_ray", 1.5),
        ("alpha_rotation", -0.1),
        ("maneuver_threshold", math.nan),
        ("maneuver_threshold", -1.0),
        ("maneuver_alpha", 2.0),
        ("camera_tau", math.nan),
        ("camera_tau", 0.0),
        ("camera_prior", math.nan),
        ("camera_prior", math.inf),
        ("camera_prior", -1.0),
        ("online_camera", 1),
        ("max_gap", math.nan),
        ("max_gap", 0.0),
        ("depth_noise", math.nan),
        ("depth_noise", -1.0),
        ("settle_lateral", math.nan),
        ("settle_lateral", -1e-4),
        ("settle_along", -1.0),
        ("settle_along", math.inf),
        ("settle_angle", 0.0),
        ("settle_angle", math.nan),
        ("overdue_margin", math.nan),
        ("overdue_margin", -1e-3),
        ("stated_jitter", math.nan),
        ("stated_jitter", -1e-3),
        ("stated_jitter", "5 ms"),
    ],
)
def test_tracking_config_checks_every_field(name, value):
    with pytest.raises(InputError, match=rf"TrackingConfig\.{name}: got"):
        TrackingConfig(**{name: value})


def test_tracking_config_accepts_its_defaults_and_edges():
    c = TrackingConfig()
    assert c.stated_jitter == 5e-3 and c.overdue_margin == 5e-3
    TrackingConfig(camera_tau=math.inf, camera_prior=0.0, alpha_rotation=1.0, overdue_margin=0.0,
                   stated_jitter=0.0, maneuver_threshold=0.0)  # fmt: skip
