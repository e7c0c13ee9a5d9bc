"""Tables built once per marker set (navigation.markers.identify.tables and build_tables):
read-only, the right shapes, one frame's noise, and the facade over them."""

import numpy as np
import pytest

from navigation.markers.batch_fit import is_fragile
from navigation.markers.geometry import default_marker, default_markers
from navigation.markers.identify.identifier import Identifier, build_tables, identify
from navigation.markers.identify.tables import FrameNoise, frame_noise, marker_tables
from navigation.sim.bench_tracking import benchmark_designs
from planning import se3
from planning.errors import InputError
from tests.navigation.markers.identify.test_identifier import CONFIG

FACE = se3.make_transform(np.diag([1.0, -1.0, -1.0]), (0.01, 0.02, 0.5))


def _arrays(obj):
    """Every numpy array inside the nested tuples / mappings of ``obj``."""
    if isinstance(obj, np.ndarray):
        yield obj
    elif isinstance(obj, tuple):
        for x in obj:
            yield from _arrays(x)
    elif hasattr(obj, "values") and not isinstance(obj, np.ndarray):
        for x in obj.values():
            yield from _arrays(x)


def test_tables_are_read_only():
    tables = build_tables(default_markers() + benchmark_designs(2), CONFIG)
    arrays = list(_arrays(tables))
    assert len(arrays) > 20
    assert not any(a.flags.writeable for a in arrays)
    with pytest.raises(ValueError):
        tables.marker_tables.leds[0, 0, 0] = 1.0
    with pytest.raises(TypeError):
        tables.cluster_tables.sizes[9] = np.zeros(0)  # a read-only mapping


def test_marker_tables_pad_to_the_largest_marker():
    markers = default_markers() + benchmark_designs(1)  # 5, 5, 5 and 4 LEDs
    mt = marker_tables(markers)
    assert mt.names == ("T", "L", "Seven", markers[3].name)
    assert mt.n_max == 5 and mt.n_leds.tolist() == [5, 5, 5, 4]
    assert mt.valid[3].tolist() == [True] * 4 + [False]
    np.testing.assert_array_equal(mt.dist[3, :4, :4], markers[3].distances)
    assert mt.dist[3, 4, 0] > 1.0 and mt.has_normal.all()
    np.testing.assert_allclose(mt.centroid[3], markers[3].leds.mean(axis=0))
    assert mt.bits.tolist() == [1, 2, 4, 8, 16]
    assert mt.fragile[0, 0b111] and not mt.fragile[0, 0b11]  # 3 LEDs hinge; < 3: no pose
    assert mt.fragile[0, 0b11111] == is_fragile(markers[0].leds)


def test_frame_noise_follows_the_noise_model():
    P = se3.apply(FACE, default_marker("T").leds)
    frame = frame_noise(P, CONFIG.noise)
    rays, var_ray, var_lat = CONFIG.noise.sigmas(P)
    np.testing.assert_allclose(frame.rays, rays, rtol=1e-12)
    np.testing.assert_allclose(frame.var_ray, var_ray, rtol=1e-12)
    np.testing.assert_allclose(frame.var_lat, var_lat, rtol=1e-12)
    np.testing.assert_allclose(frame.s2, var_ray + 2 * var_lat, rtol=1e-12)
    np.testing.assert_allclose(frame.D[0, 1], np.linalg.norm(P[0] - P[1]))
    sub = frame.subset(np.array([1, 3]))
    assert isinstance(sub, FrameNoise) and sub.P.shape == (2, 3)
    assert sub.D[0, 1] == frame.D[1, 3] and sub.s2[1] == frame.s2[3]


def test_the_identifier_is_a_facade_over_identify():
    markers = default_markers()
    ident = Identifier(markers, CONFIG)
    assert ident.markers == markers and ident.config is CONFIG
    P = se3.apply(FACE, markers[0].leds)
    a, b = ident.run(P, 1.5), identify(ident.tables, P, 1.5)
    assert a.point_index == b.point_index and a.hypotheses == b.hypotheses
    assert a.poses[0].status == b.poses[0].status and a.poses[0].has_pose
    np.testing.assert_array_equal(a.poses[0].T_cam_marker, b.poses[0].T_cam_marker)
    with pytest.raises(InputError):
        build_tables([])
    with pytest.raises(InputError):
        build_tables([default_marker("T"), default_marker("T")])
