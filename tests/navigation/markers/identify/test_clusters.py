"""The identification's cluster shortcut (navigation.markers.identify.clusters): it agrees with the
seed-and-extend search and finds markers that stand alone at their own link level."""

import numpy as np

from navigation.markers.geometry import MarkerGeometry, default_markers
from navigation.markers.identify.clusters import claim_clusters, cluster_tables
from navigation.markers.identify.identifier import build_tables, identify
from navigation.markers.identify.tables import frame_noise
from navigation.sim.bench_tracking import benchmark_designs, make_scenes
from tests.navigation.markers.identify.test_identifier import CONFIG, RIG, leds_cam, measure


def test_shortcuts_agree_with_the_general_search():
    """The cluster and signature shortcuts give the same statuses, LEDs and poses as the
    seed-and-extend search alone (the same tables without the shortcut's), on full
    markers with strays and on views with hidden LEDs, for the defaults and for a
    mixed-size marker set."""
    rng = np.random.default_rng(12)
    for markers, hide, n in ((default_markers(), 0, 40), (default_markers(), 1, 40),
                             (default_markers() + benchmark_designs(3), 0, 25)):  # fmt: skip
        quick = build_tables(markers, CONFIG)
        slow = quick._replace(cluster_tables=cluster_tables([]))  # no cluster shortcut
        assert quick.cluster_tables.sizes and not slow.cluster_tables.sizes
        for poses in make_scenes(
            RIG, markers, n, int(rng.integers(1 << 20)), (0.3, 0.8), 60.0, 70.0
        ):
            pts = []
            for m, T in zip(markers, poses):
                q = leds_cam(m, T)
                pts.append(q[np.sort(rng.permutation(m.n_leds)[hide:])] if hide else q)
            pts.append(np.mean([T[:3, 3] for T in poses], axis=0) + rng.uniform(-0.1, 0.1, (3, 3)))
            P = measure(np.vstack(pts), rng)
            a, b = identify(quick, P), identify(slow, P)
            for pa, pb in zip(a.poses, b.poses):
                assert pa.status == pb.status and pa.leds_used == pb.leds_used, (pa, pb)
                if pa.has_pose:
                    np.testing.assert_allclose(pa.T_cam_marker, pb.T_cam_marker, atol=1e-9)


def test_link_levels_and_claims():
    """The defaults link at 20 mm (one level); a mixed set gets one level per link group,
    and a full default marker among them is claimed by the shortcut alone."""
    assert cluster_tables(default_markers()).levels == (0.02,)
    mixed = default_markers() + benchmark_designs(4)
    tables = build_tables(mixed, CONFIG)
    levels = tables.cluster_tables.levels
    assert len(levels) >= 2 and levels[0] == 0.02
    assert np.all(np.diff(levels) > 5e-3)
    rng = np.random.default_rng(4)
    poses = make_scenes(RIG, mixed, 1, 4, (0.4, 0.6), 40.0, 90.0)[0]
    P = measure(np.vstack([leds_cam(m, T) for m, T in zip(mixed, poses)]), rng)
    chosen, claimed = claim_clusters(
        tables.cluster_tables, tables.marker_tables, CONFIG, frame_noise(P, CONFIG.noise)
    )
    assert {0, 1, 2} <= set(chosen)  # T, L and Seven stand alone at 20 mm
    assert claimed[:-1].sum() == sum(mixed[j].n_leds for j in chosen)
    assert not claimed[-1]  # the sentinel


def test_twins_and_labellings_of_a_symmetric_marker():
    """A mirror-symmetric marker has twin LEDs (equal distance signatures); its labellings
    permute twins only, the identity first."""
    leds = np.array([[-0.02, 0.0, 0.0], [0.02, 0.0, 0.0], [0.0, 0.03, 0.0], [0.0, -0.015, 0.0]])
    sym = MarkerGeometry("sym", leds - leds.mean(axis=0), np.array([0.0, 0.0, 1.0]))
    ct = cluster_tables([sym])
    assert ct.twins[0] == (0, 0, 2, 3)
    assert ct.perms[0] == ((0, 1, 2, 3), (1, 0, 2, 3))
    assert ct.chiral[0] is not None and ct.sizes[4].tolist() == [0]
