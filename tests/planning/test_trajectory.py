import numpy as np
import pytest

from planning.errors import TrajectoryError
from planning.se3 import frame_from_z
from planning.trajectory import (
    FeedLimits,
    Limits,
    OnlineTrajectory,
    Profile,
    ProfileBuilder,
    drilling_profile,
    point_to_point,
    pre_entry_pose,
)

MM = 1e-3
DT = 1e-3


def dense(profile, dt=DT):
    t = np.arange(0.0, profile.duration + dt / 2, dt)
    P, V, A = profile.sample_many(t)
    return t, P, V, A


def assert_within_limits(t, V, A, vmax, amax, jmax):
    vmax, amax, jmax = (
        np.broadcast_to(np.asarray(x, float), V.shape[1:]) for x in (vmax, amax, jmax)
    )
    assert np.all(np.abs(V) <= vmax * (1 + 1e-9) + 1e-12)
    assert np.all(np.abs(A) <= amax * (1 + 1e-9) + 1e-12)
    J = np.diff(A, axis=0) / np.diff(t)[:, None]  # mean jerk over each sample interval
    assert np.all(np.abs(J) <= jmax * (1 + 1e-6) + 1e-9)


def test_point_to_point_respects_limits_at_every_sample():
    rng = np.random.default_rng(0)
    for _ in range(8):
        n = int(rng.integers(1, 7))
        lim = Limits(rng.uniform(0.2, 1.0, n), rng.uniform(0.5, 3.0, n), rng.uniform(2, 20, n))
        a, b = rng.uniform(-1, 1, (2, n))
        seg = point_to_point(a, b, lim)
        prof = Profile([seg])
        t, P, V, A = dense(prof)
        assert_within_limits(t, V, A, lim.max_velocity, lim.max_acceleration, lim.max_jerk)
        np.testing.assert_allclose(P[0], a, atol=1e-12)
        np.testing.assert_allclose(prof.final.position, b, atol=1e-9)
        np.testing.assert_allclose(prof.final.velocity, 0, atol=1e-9)
        # time-optimal: some DOF reaches a limit (velocity, or acceleration on short moves)
        assert (
            np.max(np.abs(V) / lim.max_velocity) > 0.99
            or np.max(np.abs(A) / lim.max_acceleration) > 0.99
        )


def test_chained_segments_are_continuous():
    lim = Limits.uniform(3, 0.5, 2.0, 10.0)
    b = ProfileBuilder([0, 0, 0], lim).move_to([0.1, 0.2, 0.0], "a").dwell(0.3)
    prof = b.move_to([0.0, 0.1, -0.1], "b").build()
    assert [p[0] for p in prof.phases] == ["a", "dwell", "b"]
    t, P, V, A = dense(prof)
    assert_within_limits(t, V, A, 0.5, 2.0, 10.0)
    assert np.max(np.linalg.norm(np.diff(P, axis=0), axis=1)) < 0.5 * DT * np.sqrt(3) + 1e-9
    assert prof.sample(-1).phase == "a" and prof.sample(1e6).phase == "b"


def test_drilling_feed_rate_depth_dwell_retract():
    feed = FeedLimits(feed_rate=1.0 * MM, feed_acceleration=10 * MM, feed_jerk=100 * MM)
    depth = 10.5 * MM
    prof = drilling_profile(depth, feed, standoff=2 * MM, dwell=0.5)
    assert [p[0] for p in prof.phases] == ["feed", "dwell", "retract"]
    t, P, V, A = dense(prof, 2e-3)
    s = P[:, 0]
    assert s[0] == pytest.approx(-2 * MM) and s[-1] == pytest.approx(-2 * MM, abs=1e-9)
    assert s.max() == pytest.approx(depth, abs=1e-9) and np.all(s <= depth + 1e-12)
    for label, t0, t1 in prof.phases:
        m = (t >= t0) & (t <= t1)
        if label == "feed":
            assert np.all(V[m, 0] <= feed.feed_rate * (1 + 1e-9))
            assert np.all(V[m, 0] >= -1e-12)  # never backs out while feeding
            assert t1 - t0 > (depth + 2 * MM) / feed.feed_rate  # feed-rate limited
        if label == "dwell":
            np.testing.assert_allclose(s[m], depth, atol=1e-12)
            assert t1 - t0 == pytest.approx(0.5)
        if label == "retract":
            assert np.all(V[m, 0] >= -feed.retract_rate * (1 + 1e-9))
    assert_within_limits(t, V, A, feed.retract_rate, feed.retract_acceleration, feed.retract_jerk)


def test_pecking():
    prof = drilling_profile(9 * MM, pecks=3, dwell=0.0)
    labels = [p[0] for p in prof.phases]
    assert labels == ["feed 1", "clear 1", "feed 2", "clear 2", "feed 3", "retract"]
    ends = [prof.sample(t1).position[0] for _, _, t1 in prof.phases]
    np.testing.assert_allclose(ends, np.array([3, -2, 6, -2, 9, -2]) * MM, atol=1e-9)


def test_pre_entry_pose():
    T = frame_from_z([0.1, 0, -1], [0.04, -0.015, -0.05])
    P = pre_entry_pose(T, 3 * MM)
    np.testing.assert_allclose(P[:3, 3], T[:3, 3] - 3 * MM * T[:3, 2])
    np.testing.assert_allclose(P[:3, :3], T[:3, :3])


def test_online_retarget_keeps_velocity_continuous():
    vmax, amax, jmax = 0.2, 1.0, 20.0
    lim = Limits.uniform(3, vmax, amax, jmax)
    otg = OnlineTrajectory([0, 0, 0], lim, DT, target=[0.1, 0.05, 0.0])
    states = [otg.state]
    rng = np.random.default_rng(2)
    target = np.array([0.1, 0.05, 0.0])
    for k in range(3000):
        new = None
        if k in (150, 400, 700):  # the patient moved: jump the target mid-motion
            target = target + rng.uniform(-0.03, 0.03, 3)
            new = target
        states.append(otg.step(new))
        if otg.finished and k > 700:
            break
    assert otg.finished
    np.testing.assert_allclose(otg.state.position, target, atol=1e-9)
    V = np.stack([s.velocity for s in states])
    A = np.stack([s.acceleration for s in states])
    t = np.arange(len(states)) * DT
    assert_within_limits(t, V, A, vmax, amax, jmax)
    # no velocity jump at the re-targets: |Δv| per period bounded by a_max·dt
    assert np.max(np.abs(np.diff(V, axis=0))) <= amax * DT * (1 + 1e-6)


def test_online_tracks_a_moving_target():
    lim = Limits.uniform(1, 0.05, 0.5, 5.0)
    otg = OnlineTrajectory([0.0], lim, DT)
    err = []
    for k in range(4000):
        t = k * DT
        pos, vel, acc = 0.01 * np.sin(2 * t), 0.02 * np.cos(2 * t), -0.04 * np.sin(2 * t)
        s = otg.step([pos], [vel], [acc])
        err.append(abs(s.position[0] - 0.01 * np.sin(2 * (t + DT))))
    assert max(err[-1000:]) < 1e-4  # converged onto the moving target


@pytest.mark.parametrize(
    ("make", "pattern"),
    [
        (lambda: Limits([1, -1], [1, 1], [1, 1]), r"max_velocity\[1\]: got -1, expected a finite"),
        (lambda: Limits([1, 1], [1, 0], [1, 1]), r"max_acceleration\[1\]: got 0"),
        (lambda: Limits([1, 1], [1, 1], [1, np.nan]), r"max_jerk"),
        (lambda: Limits([1, 1], [1, 1], [1]), r"max_jerk: .*expected 2 finite numbers"),
        (lambda: Limits([1], [1], [1], [0.5], [0.1]), r"min_position\[0\]: got 0\.5, expected < "),
        (
            lambda: point_to_point([0], [2], Limits([1], [1], [1], [-1], [1])),
            r"target\[0\]: got 2, expected ≤ max_position \(1\)",
        ),
        (
            lambda: point_to_point(
                [0], [0.2], Limits([1], [1], [1], [-1], [0.5]), start_velocity=[1]
            ),
            r"move position\[0\]: got range .*overshoot",
        ),
        (
            lambda: point_to_point([0, 0], [1], Limits.uniform(2, 1, 1, 1)),
            r"target: .*expected 2 finite numbers",
        ),
        (
            lambda: FeedLimits(feed_rate=1.0),
            r"feed_rate: got 1 m/s, expected ≤ 0\.02 m/s \(given in mm/s\?\)",
        ),
        (lambda: FeedLimits(feed_jerk=-1), r"feed_jerk: got -1"),
        (lambda: drilling_profile(10.5), r"depth: got 10\.5 m, expected 0\.5–50 mm, in metres"),
        (lambda: drilling_profile(0.01, pecks=0), r"pecks: got 0, expected an integer 1–20"),
        (lambda: drilling_profile(0.01, dwell=-1), r"dwell duration: got -1"),
        (lambda: Profile([]), r"segments: got 0"),
        (lambda: drilling_profile(0.01).sample(float("nan")), r"t: got nan"),
        (lambda: OnlineTrajectory([0], Limits([1], [1], [1]), dt=0), r"dt: got 0"),
        (
            lambda: OnlineTrajectory([0], Limits([1], [1], [1], [-1], [1]), 0.001).step([3]),
            r"target\[0\]: got 3",
        ),
    ],
)
def test_bad_inputs(make, pattern):
    with pytest.raises(TrajectoryError, match=pattern):
        make()


class _Failing:
    """Stands in for ruckig.Ruckig to exercise the paths ruckig itself refuses."""

    def __init__(self, mode, *args):
        self.mode = mode

    def _go(self, *args):
        import ruckig

        if self.mode == "raise":
            raise ruckig.RuckigError("numerical failure")
        return ruckig.Result.ErrorExecutionTimeCalculation

    calculate = update = _go


@pytest.mark.parametrize("mode", ["raise", "result"])
def test_ruckig_failures_become_trajectory_errors(monkeypatch, mode):
    import planning.trajectory as tr

    lim = Limits.uniform(1, 1, 1, 1)
    otg = OnlineTrajectory([0], lim, DT, target=[1])
    monkeypatch.setattr(tr.ruckig, "Ruckig", lambda *a: _Failing(mode))
    pattern = r"ruckig refused the input" if mode == "raise" else r"ErrorExecutionTimeCalculation"
    with pytest.raises(TrajectoryError, match=rf"move: got .*{pattern}|move: got {pattern}"):
        point_to_point([0], [1], lim)
    otg._otg = _Failing(mode)
    with pytest.raises(TrajectoryError, match=rf"online update: got .*{pattern}|{pattern}"):
        otg.step()
