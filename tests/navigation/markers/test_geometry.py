"""Marker geometry: the default T/L/Seven, the JSON file format, validation errors."""

import json

import numpy as np
import pytest

from navigation.markers.geometry import (
    GRID,
    MarkerGeometry,
    default_marker,
    default_markers,
    load_marker,
    marker_from_dict,
    save_marker,
)
from planning.errors import (
    FileAccessError,
    FileFormatError,
    GeometryError,
    InputError,
    ShapeError,
    UnitsError,
)

DOC_COORDS_MM = {
    "T": [(-20, 0), (0, 0), (20, 0), (0, -20), (0, -40)],
    "L": [(0, 60), (0, 40), (0, 20), (0, 0), (20, 0)],
    "Seven": [(-40, 0), (-20, 0), (0, 0), (0, -20), (0, -40)],
}


def test_defaults_match_the_documented_coordinates():
    markers = default_markers()
    assert [m.name for m in markers] == ["T", "L", "Seven"]
    for m in markers:
        np.testing.assert_allclose(m.leds[:, :2] * 1000.0, DOC_COORDS_MM[m.name], atol=1e-9)
        np.testing.assert_array_equal(m.normal, [0.0, 0.0, 1.0])


@pytest.mark.parametrize("name", ["T", "L", "Seven"])
def test_defaults_are_planar_5_led_grid_patterns(name):
    m = default_marker(name)
    assert m.n_leds == 5 and m.is_planar
    np.testing.assert_allclose(m.leds[:, 2], 0.0)
    # on the 20 mm grid, every LED with a neighbour exactly 20 mm away, all connected
    cells = m.leds[:, :2] / GRID
    np.testing.assert_allclose(cells, np.round(cells), atol=1e-12)
    adj = np.isclose(m.distances, GRID)
    reached = {0}
    for _ in range(5):
        reached |= {j for i in reached for j in np.nonzero(adj[i])[0]}
    assert reached == set(range(5))


def test_defaults_are_not_congruent_to_each_other():
    segs = [m.segments() for m in default_markers()]
    for i in range(3):
        for j in range(i):
            assert np.abs(segs[i] - segs[j]).max() > 0.01


def test_file_round_trip(tmp_path):
    for m in [*default_markers(), MarkerGeometry("omni", default_marker("L").leds, None)]:
        path = save_marker(m, tmp_path / f"{m.name}.json")
        back = load_marker(path)
        assert back == m
        data = json.loads(path.read_text())
        assert set(data) == ({"name", "leds_mm"} | ({"normal"} if m.normal is not None else set()))
        np.testing.assert_allclose(np.array(data["leds_mm"]) / 1000.0, m.leds)
    assert load_marker(tmp_path / "omni.json").normal is None


def test_custom_non_planar_marker_and_normalised_normal(tmp_path):
    p = tmp_path / "probe.json"
    leds = [[0, 0, 0], [40, 0, 5], [0, 30, 0], [25, 25, 15]]
    p.write_text(json.dumps({"name": "probe", "leds_mm": leds, "normal": [0, 0, 2]}))
    m = load_marker(p)
    assert m.name == "probe" and m.n_leds == 4 and not m.is_planar
    np.testing.assert_allclose(m.leds, np.array(leds) / 1000.0)
    np.testing.assert_allclose(m.normal, [0, 0, 1])


def test_arrays_are_read_only():
    m = default_marker("T")
    with pytest.raises(ValueError):
        m.leds[0, 0] = 1.0


def _write(tmp_path, data, name="m.json"):
    p = tmp_path / name
    p.write_text(json.dumps(data))
    return p


def test_bad_marker_files(tmp_path):
    leds = [[0, 0, 0], [20, 0, 0], [0, 20, 0], [20, 30, 0]]
    cases = [
        ({"name": "probe", "leds_mm": leds[:2]}, GeometryError, r"probe\.leds_mm: got 2 LEDs"),
        ({"name": "probe", "leds_mm": leds * 3}, GeometryError, r"expected 3 to 8 LEDs"),
        (
            {"name": "probe", "leds_mm": [*leds[:3], [0.5, 0.5, 0]]},
            GeometryError,
            r"probe\.leds_mm\[3\]: got 0\.707 mm from probe\.leds_mm\[0\]",
        ),
        (
            {"name": "probe", "leds_mm": [[0, 0, 0], [10, 0, 0], [20, 0.5, 0], [40, 0, 0]]},
            GeometryError,
            r"probe\.leds_mm: got all LEDs within .* of one line",
        ),
        (
            {"name": "probe", "leds_mm": (np.array(leds) / 1000.0).tolist()},
            UnitsError,
            r"probe\.leds_mm: got largest LED spacing 0\.036\d* mm.*look like metres",
        ),
        (
            {"name": "probe", "leds_mm": [[0, 0, 0], [900, 0, 0], [0, 900, 0]]},
            UnitsError,
            r"expected a marker 1 to 500 mm across",
        ),
        (
            {"name": "probe", "leds_mm": [[0, 0, 0], [20, 0], [0, 20, 0]]},
            ShapeError,
            r"probe\.leds_mm\[1\]",
        ),
        (
            {"name": "probe", "leds_mm": [[0, 0, 0], [20, "x", 0], [0, 20, 0]]},
            ShapeError,
            r"probe\.leds_mm\[1\]: got \[20, 'x', 0\], expected \[x, y, z\]",
        ),
        ({"name": "probe"}, FileFormatError, r"probe\.leds_mm: got missing"),
        ({"leds_mm": leds}, FileFormatError, r"name: got None"),
        ({"name": "probe", "leds_mm": leds, "normal": [0, 0, 0]}, GeometryError, r"probe\.normal"),
        ({"name": "probe", "leds_mm": leds, "normal": [0, 1]}, ShapeError, r"probe\.normal"),
        ([1, 2, 3], FileFormatError, r"marker: got list, expected a JSON object"),
    ]
    for data, exc, pattern in cases:
        with pytest.raises(exc, match=pattern):
            load_marker(_write(tmp_path, data))
    # the file name is in the message of geometry errors
    with pytest.raises(GeometryError, match=r"in .*m\.json"):
        load_marker(_write(tmp_path, cases[0][0]))


def test_unreadable_files(tmp_path):
    with pytest.raises(FileAccessError, match="cannot read marker file"):
        load_marker(tmp_path / "nope.json")
    p = tmp_path / "broken.json"
    p.write_text("{not json")
    with pytest.raises(FileFormatError, match="not valid JSON"):
        load_marker(p)


def test_constructor_validation():
    with pytest.raises(UnitsError, match="look like mm; MarkerGeometry takes metres"):
        MarkerGeometry("T", default_marker("T").leds * 1000.0)
    with pytest.raises(InputError, match=r"marker\.name"):
        MarkerGeometry("", default_marker("T").leds)
    with pytest.raises(ShapeError, match=r"x\.leds_mm"):
        MarkerGeometry("x", np.zeros((4, 2)))
    with pytest.raises(ShapeError, match=r"x\.leds_mm\[2\]: got .*expected finite"):
        MarkerGeometry("x", [[0, 0, 0], [0.02, 0, 0], [np.nan, 0, 0], [0, 0.02, 0]])
    with pytest.raises(InputError, match="one of"):
        default_marker("Z")
    assert (
        marker_from_dict({"name": "a", "leds_mm": [[0, 0, 0], [20, 0, 0], [0, 20, 0]]}).n_leds == 3
    )


def test_non_utf8_and_directory(tmp_path):
    p = tmp_path / "latin1.json"
    p.write_bytes('{"name": "sonde-\xe9", "leds_mm": []}'.encode("latin-1"))
    with pytest.raises(
        FileFormatError, match=r"latin1\.json: not UTF-8 text \(byte 0xe9 at offset 16\)"
    ):
        load_marker(p)
    with pytest.raises(
        FileAccessError, match=r"marker file: got .*expected a file, not a directory"
    ):
        load_marker(tmp_path)
