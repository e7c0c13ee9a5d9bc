"""The identification's cluster shortcut (navigation.markers.identify.clusters): it agrees with the
seed-and-extend search and finds markers that stand alone at their own link level."""

import numpy as np

from navigation.markers.geometry import default_markers
from navigation.markers.identify.identifier import Identifier
from navigation.sim.bench_tracking import benchmark_designs, make_scenes
from tests.navigation.markers.identify.test_identifier import CONFIG, RIG, leds_cam, measure


def test_shortcuts_agree_with_the_general_search():
    """The cluster and signature shortcuts give the same statuses, LEDs and poses as the
    seed-and-extend search alone, on full markers with strays and on views with hidden
    LEDs, for the defaults and for a mixed-size marker set."""
    rng = np.random.default_rng(12)
    for markers, hide, n in ((default_markers(), 0, 40), (default_markers(), 1, 40),
                             (default_markers() + benchmark_designs(3), 0, 25)):  # fmt: skip
        quick = Identifier(markers, CONFIG)
        slow = Identifier(markers, CONFIG)
        slow.cl_sizes = {}  # no cluster shortcut
        slow.fast[:] = False  # no signature shortcut
        for poses in make_scenes(
            RIG, markers, n, int(rng.integers(1 << 20)), (0.3, 0.8), 60.0, 70.0
        ):
            pts = []
            for m, T in zip(markers, poses):
                q = leds_cam(m, T)
                pts.append(q[np.sort(rng.permutation(m.n_leds)[hide:])] if hide else q)
            pts.append(np.mean([T[:3, 3] for T in poses], axis=0) + rng.uniform(-0.1, 0.1, (3, 3)))
            P = measure(np.vstack(pts), rng)
            a, b = quick.run(P), slow.run(P)
            for pa, pb in zip(a.poses, b.poses):
                assert pa.status == pb.status and pa.leds_used == pb.leds_used, (pa, pb)
                if pa.has_pose:
                    np.testing.assert_allclose(pa.T_cam_marker, pb.T_cam_marker, atol=1e-9)


def test_link_levels_and_claims():
    """The defaults link at 20 mm (one level); a mixed set gets one level per link group,
    and a full default marker among them is claimed by the shortcut alone."""
    assert Identifier(default_markers(), CONFIG).cl_levels == [0.02]
    mixed = default_markers() + benchmark_designs(4)
    ident = Identifier(mixed, CONFIG)
    assert len(ident.cl_levels) >= 2 and ident.cl_levels[0] == 0.02
    assert np.all(np.diff(ident.cl_levels) > 5e-3)
    rng = np.random.default_rng(4)
    poses = make_scenes(RIG, mixed, 1, 4, (0.4, 0.6), 40.0, 90.0)[0]
    P = measure(np.vstack([leds_cam(m, T) for m, T in zip(mixed, poses)]), rng)
    chosen, claimed = {}, np.zeros(len(P) + 1, dtype=bool)
    nm = ident.config.noise
    _, var_ray, var_lat = nm.sigmas(P)
    from scipy.spatial.distance import cdist

    ident._clusters(P, cdist(P, P), var_ray, var_ray + 2 * var_lat, chosen, claimed)
    assert {0, 1, 2} <= set(chosen)  # T, L and Seven stand alone at 20 mm
    assert claimed[:-1].sum() == sum(mixed[j].n_leds for j in chosen)
