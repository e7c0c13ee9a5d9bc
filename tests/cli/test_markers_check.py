"""``dentnav markers check``: the design checker on the command line."""

import json

from dentnav.cli import main
from navigation.markers.geometry import MarkerGeometry, save_marker


def test_defaults_table_says_ambiguous(capsys):
    assert main(["markers", "check"]) == 0
    out = capsys.readouterr().out
    assert "T / L" in out and "Seven" in out
    assert "Verdict: distinct when fully visible; AMBIGUOUS" in out
    assert "T with LED(s) 2 hidden looks like L" in out


def test_json_and_strict(capsys):
    assert main(["markers", "check", "--json", "--hidden", "1"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["ambiguous"] is True
    assert {d["name"] for d in data["designs"]} == {"T", "L", "Seven"}
    assert all(len(d["views"]) == 2 for d in data["designs"])
    assert main(["markers", "check", "--strict"]) == 1
    capsys.readouterr()


def test_custom_files_with_and_without_defaults(tmp_path, capsys):
    import numpy as np

    probe = MarkerGeometry(
        "probe", np.array([[5, 50, 0], [15, 20, 0], [60, 35, 0], [55, 10, 0]]) / 1e3, None
    )
    path = save_marker(probe, tmp_path / "probe.json")
    assert main(["markers", "check", str(path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [d["name"] for d in data["designs"]] == ["probe"] and data["pairs"] == []
    assert data["designs"][0]["duplicate_segments"] == 0
    assert main(["markers", "check", str(path), "--with-defaults", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [d["name"] for d in data["designs"]] == ["T", "L", "Seven", "probe"]


def test_bad_files_one_line_error(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"name": "probe", "leds_mm": [[0, 0, 0], [20, 0, 0]]}))
    assert main(["markers", "check", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("dentnav: error: probe.leds_mm: got 2 LEDs, expected 3 to 8 LEDs")
    assert "\n" not in err
    assert main(["markers", "check", str(tmp_path / "missing.json")]) == 2
    assert "cannot read marker file" in capsys.readouterr().err
    t = tmp_path / "t.json"
    t.write_text(json.dumps({"name": "T", "leds_mm": [[0, 0, 0], [20, 0, 0], [0, 20, 0]]}))
    assert main(["markers", "check", str(t), "--with-defaults"]) == 2
    assert "used twice" in capsys.readouterr().err


def _one_error(capsys):
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("dentnav: error: ") and "Traceback" not in err
    return lines[0]


def test_non_utf8_marker_file(tmp_path, capsys):
    bad = tmp_path / "probe.json"
    bad.write_bytes(b"\xff\xfe{\x00")
    assert main(["markers", "check", str(bad)]) == 2
    assert "probe.json: not UTF-8 text (byte 0xff at offset 0)" in _one_error(capsys)


def test_directory_empty_and_missing_files(tmp_path, capsys):
    assert main(["markers", "check", str(tmp_path)]) == 2
    assert "expected a file, not a directory" in _one_error(capsys)
    (tmp_path / "empty.json").write_text("")
    assert main(["markers", "check", str(tmp_path / "empty.json")]) == 2
    assert "empty.json: not valid JSON" in _one_error(capsys)
    assert main(["markers", "check", str(tmp_path / "nope.json")]) == 2
    assert "cannot read marker file" in _one_error(capsys)


def test_flags_in_their_own_names_and_units(capsys):
    for argv, message in (
        (["--hidden", "-1"], "--hidden: got -1, expected 0 to 5 LEDs"),
        (["--hidden", "9"], "--hidden: got 9"),
        (["--confusable-mm", "nan"], "--confusable-mm: got nan, expected an RMS > 0 and ≤ 20 mm"),
        (["--confusable-mm", "-5"], "--confusable-mm: got -5"),
        (["--confusable-mm", "inf"], "--confusable-mm: got inf"),
    ):
        assert main(["markers", "check", *argv]) == 2, argv
        line = _one_error(capsys)
        assert message in line and "_m" not in line, line


def test_predicted_tip_error_per_design(capsys):
    """West & Maurer's tip error: the L, whose in-plane rotation rests on one foot LED, is
    the worst of the three at a 100 mm lever arm; the JSON carries it in mm."""
    import json as _json

    assert (
        main(["markers", "check", "--json", "--tip-offset-mm", "100", "--led-noise-mm", "0.1"]) == 0
    )
    tips = _json.loads(capsys.readouterr().out)["tip_error"]
    assert set(tips) == {"T", "L", "Seven"}
    worst = {k: v["in_plane_worst_mm"] for k, v in tips.items()}
    assert max(worst, key=worst.get) == "L"
    assert all(v["in_plane_best_mm"] <= v["in_plane_worst_mm"] for v in tips.values())
    assert tips["T"]["offset_mm"] == 100 and tips["T"]["led_noise_mm"] == 0.1
    assert main(["markers", "check", "--led-noise-mm", "nan"]) == 2
    assert "--led-noise-mm: got nan" in capsys.readouterr().err


def test_mounting_chosen_for_the_site(capsys):
    """Tilted about its column the L's predicted error at a site 100 mm across it falls
    several-fold against face-on (the stereo camera's depth noise no longer carries the
    column's rotation); the JSON carries the tilt and both errors."""
    assert main(["markers", "check", "--json", "--hidden", "0"]) == 0
    mounts = json.loads(capsys.readouterr().out)["mounting"]
    assert set(mounts) == {"T", "L", "Seven"}
    L = mounts["L"]
    assert 20.0 <= abs(L["tilt_deg"]) <= 45.0 and L["tip_error_mm"] < 0.5 * L["face_on_mm"]
    assert L["distance_mm"] == 550.0 and L["centroid_noise_px"] == 0.1
    assert main(["markers", "check", "--distance-mm", "50"]) == 2
    assert "--distance-mm: got 50" in capsys.readouterr().err
