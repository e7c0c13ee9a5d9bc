"""Geometric identification on triangulated points (projection + 0.1 px noise + stereo)."""

import dataclasses
import itertools

import numpy as np
import pytest

from navigation.markers.design import DesignCheckConfig, check_designs
from navigation.markers.geometry import MarkerGeometry, default_marker, default_markers
from navigation.markers.identify.identifier import (
    Identifier,
    IdentifyConfig,
    NoiseModel,
    PosePrior,
    identify_markers,
)
from navigation.markers.pose import MarkerStatus
from navigation.markers.rigid import rigid_fit
from navigation.sim.bench_tracking import make_scenes
from navigation.vision.camera import bumblebee2
from navigation.vision.stereo import triangulate
from planning import se3
from planning.errors import InputError, ShapeError

RIG = bumblebee2()
NOISE_PX = 0.1
CONFIG = IdentifyConfig(noise=NoiseModel.from_rig(RIG, NOISE_PX))

#: Three 5-LED designs (mm, z = 0) that the design checker calls distinct with one LED
#: hidden (no 1-hidden view fits another design or pose within 4 mm RMS).
DISTINCT_MM = {
    "P1": [(20, 40), (55, 40), (45, 5), (20, 10), (40, 50)],
    "P2": [(20, 30), (45, 35), (25, 50), (50, 0), (35, 5)],
    "P3": [(60, 30), (5, 50), (5, 15), (35, 50), (55, 10)],
}


def distinct_markers():
    out = []
    for name, p in DISTINCT_MM.items():
        leds = np.c_[np.array(p, float), np.zeros(5)] / 1000.0
        out.append(MarkerGeometry(name, leds - leds.mean(axis=0), np.array([0, 0, 1.0])))
    return out


def measure(points_cam, rng, noise_px=NOISE_PX):
    """Project into both cameras, add centroid noise, triangulate (as the tracker does)."""
    pl, pr = RIG.project(points_cam)
    pl = pl + rng.normal(scale=noise_px, size=pl.shape)
    pr = pr + rng.normal(scale=noise_px, size=pr.shape)
    return triangulate(RIG, pl, pr).points


def leds_cam(marker, T):
    return se3.apply(T, marker.leds)


def run_trials(markers, n, seed, hide=0, stray=0, depth=(0.3, 0.8), tilt=60.0, sep=60.0):
    """Identify ``n`` seeded scenes; returns (per-marker outcomes, position errors [m],
    rotation errors [rad]).  Outcome: 'ok'/'partial' with a correct pose, 'wrong' (an
    LED of the reported pose more than 10 mm from the truth: a wrong identification),
    'ambiguous' or 'missing'."""
    rng = np.random.default_rng(seed)
    scenes = make_scenes(RIG, markers, n, seed, depth, tilt, sep)
    ident = Identifier(markers, CONFIG)
    outcomes, pos, rot = [], [], []
    for poses in scenes:
        pts = []
        for m, T in zip(markers, poses):
            q = leds_cam(m, T)
            if hide:
                q = q[np.sort(rng.permutation(m.n_leds)[hide:])]
            pts.append(q)
        centre = np.mean([T[:3, 3] for T in poses], axis=0)
        pts.append(centre + rng.uniform(-0.12, 0.12, size=(stray, 3)))  # stray reflections
        P = measure(np.vstack(pts), rng)
        P = P[rng.permutation(len(P))]
        res = ident.run(P)
        for m, T, mp in zip(markers, poses, res.poses):
            if not mp.has_pose:
                outcomes.append(mp.status.value)
                continue
            e_p = np.linalg.norm(mp.T_cam_marker[:3, 3] - T[:3, 3])
            e_r = se3.rotation_distance(mp.T_cam_marker, T)
            e_led = np.linalg.norm(leds_cam(m, mp.T_cam_marker) - leds_cam(m, T), axis=1)
            if e_led.max() > 10e-3:
                outcomes.append("wrong")
                continue
            outcomes.append(mp.status.value)
            pos.append(e_p)
            rot.append(e_r)
    return outcomes, np.array(pos), np.array(rot)


def fraction(outcomes, statuses=("ok", "partial")):
    return sum(o in statuses for o in outcomes) / len(outcomes)


# --- accuracy and robustness -------------------------------------------------------------


def test_full_markers_identified_with_accurate_pose():
    markers = default_markers()
    out, pos, rot = run_trials(markers, 200, seed=1)
    assert out.count("wrong") == 0
    assert fraction(out, ("ok",)) >= 0.995
    print(f"full: ok {fraction(out, ('ok',)):.4f}, pos RMS {np.sqrt(np.mean(pos**2)) * 1e3:.3f} mm")
    assert np.degrees(np.sqrt(np.mean(rot**2))) < 2.0


def test_position_error_at_half_a_metre():
    out, pos, rot = run_trials(default_markers(), 100, seed=2, depth=(0.48, 0.52))
    rms = np.sqrt(np.mean(pos**2))
    print(
        f"0.5 m: position RMS {rms * 1e3:.3f} mm, rotation RMS {np.degrees(np.sqrt(np.mean(rot**2))):.3f}°"
    )
    assert fraction(out, ("ok",)) >= 0.995
    assert rms <= 0.35e-3  # issue bound 0.5 mm; measured 0.24 mm (marker origin)


def test_one_hidden_led_and_strays_distinct_designs():
    """Designs the checker calls distinct with one LED hidden: ≥ 98 % identified."""
    out, pos, _ = run_trials(distinct_markers(), 150, seed=3, hide=1, stray=3)
    print(f"distinct designs, 1 hidden + 3 strays: {fraction(out):.4f}")
    assert out.count("wrong") == 0
    assert fraction(out, ("partial",)) >= 0.98
    assert np.sqrt(np.mean(pos**2)) < 1.0e-3  # 4 of 5 LEDs, 0.3–0.8 m


def exclusivity_bound(markers):
    """Best single-frame identification rate with one random LED hidden per marker, all
    markers in view: a view is a candidate for its own design and for every design the
    checker finds it congruent with (facing respected); the markers are assigned to the
    views one-to-one (each marker appears once), and a marker counts as identified when
    every consistent assignment gives it the same view.  Degenerate views count for no one.
    """
    check = check_designs(markers, DesignCheckConfig(max_hidden=1))
    names = [m.name for m in markers]
    cand = {}
    for r in check.designs:
        for h in range(r.n_leds):
            others = {c.other for c in r.confusions if c.hidden == (h,)}
            cand[(r.name, h)] = set() if (h,) in r.degenerate else {r.name} | others
    hits = total = 0
    for view in itertools.product(*(range(m.n_leds) for m in markers)):
        sets = [cand[(n, h)] for n, h in zip(names, view)]
        sols = [
            a
            for a in itertools.product(*(sorted(c) or [None] for c in sets))
            if len({x for x in a if x}) == sum(x is not None for x in a)
        ]
        for i, n in enumerate(names):
            total += 1
            hits += all(a[i] == n for a in sols)
    return hits / total


def test_one_hidden_led_and_strays_default_markers():
    """The default T/L/Seven are ambiguous in some 1-hidden views (see the design check):
    those come back ambiguous or missing, never as a wrong pose; the others are found —
    frame by frame as often as the designs allow (the global choice gives each marker one
    view, which resolves a shared view once the other marker is found elsewhere)."""
    out, _, _ = run_trials(default_markers(), 150, seed=4, hide=1, stray=3)
    assert out.count("wrong") == 0
    frac = fraction(out)
    bound = exclusivity_bound(default_markers())
    print(
        f"defaults, 1 hidden + 3 strays: identified {frac:.4f} (bound {bound:.4f}); "
        f"{dict(zip(*np.unique(out, return_counts=True)))}"
    )
    assert 0.76 <= bound <= 0.78  # 9 of the 15 one-hidden views are identifiable alone
    assert abs(frac - bound) <= 0.06  # 450 markers: ±2 % sampling σ, a few lost to strays


def test_single_marker_views_agree_with_the_design_checker():
    """For every view with one hidden LED, identification finds the marker exactly when
    the checker calls that view identifiable, and reports ambiguity otherwise."""
    markers = default_markers()
    check = check_designs(markers, DesignCheckConfig(max_hidden=1))
    confused = {(c.design, c.hidden) for r in check.designs for c in r.confusions}
    degenerate = {(r.name, d) for r in check.designs for d in r.degenerate}
    ident = Identifier(markers, CONFIG)
    T = se3.make_transform(np.eye(3) @ np.diag([1, -1, -1]), (0.02, 0.01, 0.5))  # faces cam
    for m in markers:
        for hidden in itertools.combinations(range(m.n_leds), 1):
            vis = [i for i in range(m.n_leds) if i not in hidden]
            res = ident.run(leds_cam(m, T)[vis]).poses
            mine = res[[x.name for x in markers].index(m.name)]
            if (m.name, hidden) in degenerate:
                assert mine.status is MarkerStatus.MISSING
            elif (m.name, hidden) in confused:
                assert mine.status is MarkerStatus.AMBIGUOUS, (m.name, hidden)
            else:
                assert mine.status is MarkerStatus.PARTIAL, (m.name, hidden)
                np.testing.assert_allclose(mine.T_cam_marker, T, atol=1e-9)
            # never another marker with a pose on these points
            assert all(not p.has_pose for p in res if p.name != m.name)


def test_stray_points_alone_never_give_a_marker():
    rng = np.random.default_rng(5)
    markers = default_markers()
    ident = Identifier(markers, CONFIG)
    false = 0
    for _ in range(500):
        centre = np.array([0.0, 0.0, rng.uniform(0.3, 0.8)])
        P = measure(centre + rng.uniform(-0.1, 0.1, size=(20, 3)), rng)
        false += sum(p.has_pose for p in ident.run(P).poses)
    assert false == 0


def test_why_four_leds_by_default():
    """Three points on the markers' own 20 mm grid: with the default rule (≥ 4 LEDs) never
    a pose; allowing 3-LED poses, some grid triangles are taken for a marker — the reason
    3-LED poses are off by default (random strays: 44 false poses per 1000 frames of 20)."""
    rng = np.random.default_rng(6)
    g = np.array([(x, y, 0) for x in range(0, 100, 20) for y in range(0, 100, 20)]) / 1e3
    triples = [list(t) for t in itertools.combinations(range(25), 3)][::7]
    strict = Identifier(default_markers(), CONFIG)
    loose = Identifier(default_markers(), dataclasses.replace(CONFIG, min_leds=3))
    flip = np.diag([1.0, -1.0, -1.0])  # the grid faces the camera
    n_strict = n_loose = 0
    for t in triples:
        P = measure(g[t] @ flip.T + [0, 0, 0.5], rng)
        n_strict += sum(p.has_pose for p in strict.run(P).poses)
        n_loose += sum(p.has_pose for p in loose.run(P).poses)
    assert n_strict == 0
    assert n_loose > 0


def test_no_points_is_missing_not_an_error():
    for P in (np.zeros((0, 3)), np.array([[0.0, 0.0, 0.5], [0.02, 0.0, 0.5]])):
        res = identify_markers(P, default_markers(), CONFIG, timestamp=1.5)
        assert [p.status for p in res] == [MarkerStatus.MISSING] * 3
        assert all(p.timestamp == 1.5 and p.T_cam_marker is None for p in res)


def test_flip_resolved_by_facing():
    """The T has a mirror axis: the same points fit two poses, one facing away."""
    T_mark = default_marker("T")
    face = se3.make_transform(np.diag([1.0, -1.0, -1.0]), (0.0, 0.0, 0.5))  # z toward cam
    res = identify_markers(leds_cam(T_mark, face), [T_mark], CONFIG)[0]
    assert res.status is MarkerStatus.OK
    np.testing.assert_allclose(res.T_cam_marker, face, atol=1e-9)  # not the mirror pose
    # the L is chiral: seen from behind it is a mirrored L, which is not the L
    L = default_marker("L")
    away = se3.make_transform(np.eye(3), (0.0, 0.0, 0.5))  # LEDs shine away from the camera
    assert identify_markers(leds_cam(L, away), [L], CONFIG)[0].status is MarkerStatus.MISSING
    mirrored = MarkerGeometry("J", L.leds * [-1, 1, 1], L.normal)
    assert identify_markers(leds_cam(mirrored, face), [L], CONFIG)[0].status is (
        MarkerStatus.MISSING
    )
    omni = MarkerGeometry("T", T_mark.leds, None)  # no facing: two poses fit
    assert identify_markers(leds_cam(omni, face), [omni], CONFIG)[0].status is (
        MarkerStatus.AMBIGUOUS
    )


def test_reject_fragile_option():
    """Poses hinging on one LED can be refused: the full L (column + foot) and the T
    without a bar end; the T without its centre LED stays."""
    T = se3.make_transform(np.diag([1.0, -1.0, -1.0]), (0.0, 0.0, 0.5))
    cfg = dataclasses.replace(CONFIG, reject_fragile=True)
    L, Tm = default_marker("L"), default_marker("T")
    assert identify_markers(leds_cam(L, T), [L], cfg)[0].status is MarkerStatus.MISSING
    assert identify_markers(leds_cam(L, T), [L], CONFIG)[0].status is MarkerStatus.OK
    assert identify_markers(leds_cam(Tm, T)[1:], [Tm], cfg)[0].status is MarkerStatus.MISSING
    assert identify_markers(leds_cam(Tm, T)[[0, 2, 3, 4]], [Tm], cfg)[0].status is (
        MarkerStatus.PARTIAL
    )


def test_collinear_view_has_no_pose():
    L = default_marker("L")
    T = se3.make_transform(np.diag([1.0, -1.0, -1.0]), (0.0, 0.0, 0.5))
    res = identify_markers(leds_cam(L, T)[:4], [L], CONFIG)[0]  # the column of 4
    assert res.status is MarkerStatus.MISSING


def test_ambiguous_view_between_markers():
    """L without its top LED is an L-tetromino, also found in the T and the Seven."""
    markers = default_markers()
    L = markers[1]
    T = se3.make_transform(np.diag([1.0, -1.0, -1.0]), (0.0, 0.0, 0.5))
    res = identify_markers(leds_cam(L, T)[1:], markers, CONFIG)
    assert res[1].status is MarkerStatus.AMBIGUOUS
    assert not any(p.has_pose for p in res)
    # with the real T and Seven also in view, the L-tetromino can only be the L
    rng = np.random.default_rng(7)
    scene = make_scenes(RIG, markers, 1, 7)[0]
    pts = [
        leds_cam(markers[0], scene[0]),
        leds_cam(L, scene[1])[1:],
        leds_cam(markers[2], scene[2]),
    ]
    res = Identifier(markers, CONFIG).run(measure(np.vstack(pts), rng))
    assert [p.status for p in res.poses] == [
        MarkerStatus.OK,
        MarkerStatus.PARTIAL,
        MarkerStatus.OK,
    ]
    assert res.poses[1].leds_used == (1, 2, 3, 4)


def test_point_index_and_timestamp():
    rng = np.random.default_rng(8)
    markers = default_markers()
    scene = make_scenes(RIG, markers, 1, 8)[0]
    P = np.vstack([leds_cam(m, T) for m, T in zip(markers, scene)])
    perm = rng.permutation(len(P))
    res = Identifier(markers, CONFIG).run(P[perm], timestamp=2.25)
    for j, (mp, idx) in enumerate(zip(res.poses, res.point_index)):
        assert mp.status is MarkerStatus.OK and mp.timestamp == 2.25
        assert mp.leds_used == (0, 1, 2, 3, 4)
        np.testing.assert_array_equal(perm[list(idx)], 5 * j + np.arange(5))


def test_bad_input():
    with pytest.raises(ShapeError, match="points_cam"):
        identify_markers(np.zeros((4, 2)), default_markers())
    with pytest.raises(ShapeError, match="points_cam"):
        identify_markers([[0, 0, np.nan]] * 4, default_markers())
    with pytest.raises(InputError, match="unique marker names"):
        Identifier([default_marker("T"), default_marker("T")])
    with pytest.raises(InputError, match="at least one marker"):
        Identifier([])
    with pytest.raises(InputError, match=r"IdentifyConfig\.min_leds"):
        IdentifyConfig(min_leds=2)
    with pytest.raises(InputError, match=r"IdentifyConfig\.distance_tol_m"):
        IdentifyConfig(distance_tol_m=0.0)
    with pytest.raises(InputError, match=r"NoiseModel\.baseline_m"):
        NoiseModel(baseline_m=-1.0)


# --- continuity (priors) and suspect points ---------------------------------------------------

FACE = se3.make_transform(np.diag([1.0, -1.0, -1.0]), (0.01, 0.02, 0.5))  # z toward the camera


def _names():
    return [m.name for m in default_markers()]


def test_prior_resolves_a_view_shared_by_two_markers():
    """The T without a bar end is an L-tetromino, also a Seven without its stem end: alone
    it is ambiguous; with the T's last pose nearby it is the T (pose fitted on the points)."""
    markers = default_markers()
    ident = Identifier(markers, CONFIG)
    T_mark = markers[0]
    pts = leds_cam(T_mark, FACE)[1:]  # LED 0 hidden
    alone = ident.run(pts).poses
    assert alone[0].status is MarkerStatus.AMBIGUOUS and not any(p.has_pose for p in alone)
    moved = se3.make_transform(np.eye(3), (0.004, -0.003, 0.002)) @ FACE  # last frame's pose
    prior = {"T": PosePrior(moved, 1 / 48)}
    res = ident.run(pts, prior=prior)
    assert res.poses[0].status is MarkerStatus.PARTIAL
    assert res.poses[0].leds_used == (1, 2, 3, 4)
    np.testing.assert_allclose(res.poses[0].T_cam_marker, FACE, atol=1e-9)  # from the points
    assert not res.poses[2].has_pose  # the Seven is not there
    # a prior of the *Seven* at that place would make it the Seven: the prior decides only
    # between interpretations that both fit the points
    S = markers[2]
    fit = rigid_fit(pts, S.leds[[2, 3, 1, 0]])  # Seven without LED 4 on the same points
    assert fit.rms < 1e-9 and (fit.T_a_b[:3, :3] @ S.normal)[2] < 0  # fits, faces the camera
    seven = ident.run(pts, prior={"Seven": PosePrior(fit.T_a_b, 0.0)}).poses
    assert seven[2].status is MarkerStatus.PARTIAL and not seven[0].has_pose


def test_prior_far_away_or_too_old_changes_nothing():
    markers = default_markers()
    ident = Identifier(markers, CONFIG)
    pts = leds_cam(markers[0], FACE)[1:]
    far = se3.make_transform(np.eye(3), (0.08, 0.0, 0.0)) @ FACE  # 80 mm away
    turned = FACE @ se3.make_transform(se3.from_rotvec([0, 0, np.radians(40)])[:3, :3], (0, 0, 0))
    for prior in ({"T": PosePrior(far, 0.02)}, {"T": PosePrior(turned, 0.02)}):
        assert ident.run(pts, prior=prior).poses[0].status is MarkerStatus.AMBIGUOUS
    # the motion bound grows with the prior's age: 80 mm in 0.2 s (0.4 m/s) is plausible
    slow = dataclasses.replace(CONFIG, prior_speed_m_s=0.1)
    assert Identifier(markers, slow).run(pts, prior={"T": PosePrior(far, 0.2)}).poses[0].status is (
        MarkerStatus.AMBIGUOUS
    )
    assert ident.run(pts, prior={"T": PosePrior(far, 0.2)}).poses[0].status is MarkerStatus.PARTIAL


def test_prior_never_passes_a_failing_fit():
    """A prior gives no pose the points do not support: a displaced LED is dropped (the other
    LEDs fit), and points that fit no marker stay unexplained."""
    markers = default_markers()
    ident = Identifier(markers, CONFIG)
    pts = leds_cam(markers[0], FACE)[1:].copy()
    pts[2] += [0.0, 0.0, 0.006]  # LED 3 of the T 6 mm off (≫ noise)
    prior = {"T": PosePrior(FACE, 0.0)}
    assert not ident.run(pts).poses[0].has_pose
    res = ident.run(pts, prior=prior).poses[0]
    assert res.status is MarkerStatus.PARTIAL and res.leds_used == (1, 2, 4)  # 3 good LEDs
    np.testing.assert_allclose(res.T_cam_marker, FACE, atol=1e-9)
    scrambled = pts + np.random.default_rng(9).normal(scale=0.004, size=pts.shape)
    assert not any(p.has_pose for p in ident.run(scrambled, prior=prior).poses)
    # three LEDs without a prior: never a pose by default
    assert not ident.run(leds_cam(markers[0], FACE)[[1, 2, 4]]).poses[0].has_pose


def test_suspect_points_are_left_out_of_the_pose():
    """A suspect point (merged spot) identifies its marker but does not pose it: the T is
    refitted without it (partial); the L without its foot has no pose (collinear)."""
    markers = default_markers()
    ident = Identifier(markers, CONFIG)
    T_mark, L = markers[0], markers[1]
    pts = leds_cam(T_mark, FACE)
    pts[2] += FACE[:3, :3] @ [0, 0, 0.005]  # bar end 5 mm off along the marker normal
    sus = np.zeros(5, dtype=bool)
    sus[2] = True
    res = ident.run(pts, suspect=sus)
    assert res.poses[0].status is MarkerStatus.PARTIAL and res.poses[0].leds_used == (0, 1, 3, 4)
    np.testing.assert_allclose(res.poses[0].T_cam_marker, FACE, atol=1e-9)
    assert res.point_index[0] == (0, 1, 3, 4)
    # the L's foot is its only lever arm about the column: a depth error of the foot turns
    # the pose about the column with a near-perfect fit — unless the foot is suspect
    q = leds_cam(L, FACE)
    axis = FACE[:3, :3] @ [0, 1.0, 0]  # the column
    turned = se3.from_rotvec(axis * np.radians(15))
    q[4] = q[3] + turned[:3, :3] @ (q[4] - q[3])
    plain = ident.run(q).poses[1]
    assert plain.status is MarkerStatus.OK and plain.rms < 1e-6  # wrong, but fits perfectly
    assert np.degrees(se3.rotation_distance(plain.T_cam_marker, FACE)) > 10
    sus = np.array([False, False, False, False, True])
    assert ident.run(q, suspect=sus).poses[1].status is MarkerStatus.AMBIGUOUS


def test_prior_and_suspect_bad_input():
    ident = Identifier(default_markers(), CONFIG)
    pts = leds_cam(default_marker("T"), FACE)
    with pytest.raises(InputError, match="suspect"):
        ident.run(pts, suspect=np.zeros(4, dtype=bool))
    with pytest.raises(InputError, match="suspect"):
        ident.run(pts, suspect=np.zeros(5))
    with pytest.raises(InputError, match=r"prior\['T'\]"):
        ident.run(pts, prior={"T": FACE})
    with pytest.raises(InputError, match=r"prior\['T'\]\.age"):
        ident.run(pts, prior={"T": PosePrior(FACE, -1.0)})
    with pytest.raises(ShapeError, match=r"prior\['T'\]\.T_cam_marker"):
        ident.run(pts, prior={"T": PosePrior(np.eye(3), 0.0)})
    for name in ("prior_speed_m_s", "prior_bonus", "prior_rotation_rad"):
        with pytest.raises(InputError, match=rf"IdentifyConfig\.{name}"):
            IdentifyConfig(**{name: -1.0})
    with pytest.raises(InputError, match=r"IdentifyConfig\.prior_min_leds"):
        IdentifyConfig(prior_min_leds=2)


def test_skipped_markers_are_not_looked_for():
    """``skip``: markers found elsewhere (the tracker's windows) are not looked for —
    reported missing even when all their LEDs are among the points (the cluster
    shortcut's claim given back), the others identified as without ``skip``, on the same
    points; a marker index outside the set raises."""
    markers = default_markers()
    scene = make_scenes(RIG, markers, 1, 9)[0]
    P = np.vstack([leds_cam(m, T) for m, T in zip(markers, scene)])
    ident = Identifier(markers, CONFIG)
    full = ident.run(P)
    assert all(mp.status is MarkerStatus.OK for mp in full.poses)
    for skip in ([1], [0, 2], (2,)):
        res = ident.run(P, skip=skip)
        for j, (mp, idx) in enumerate(zip(res.poses, res.point_index)):
            if j in skip:
                assert mp.status is MarkerStatus.MISSING and idx == ()
            else:
                assert mp.status is MarkerStatus.OK
                assert idx == full.point_index[j]
                np.testing.assert_allclose(mp.T_cam_marker, full.poses[j].T_cam_marker)
    # the skipped marker's points left out (as the tracker does): the rest as before
    rest = np.delete(P, list(full.point_index[1]), axis=0)
    res = ident.run(rest, skip=[1], prior={"L": PosePrior(scene[1], 0.0)})
    assert [mp.status for mp in res.poses] == [
        MarkerStatus.OK,
        MarkerStatus.MISSING,
        MarkerStatus.OK,
    ]
    assert all(mp.status is MarkerStatus.MISSING for mp in ident.run(P, skip=[0, 1, 2]).poses)
    with pytest.raises(InputError, match="skip"):
        ident.run(P, skip=[3])
    with pytest.raises(InputError, match="skip"):
        ident.run(P, skip=[-1])
