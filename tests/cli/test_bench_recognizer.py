"""``dentnav bench recognizer --json``: a tiny run, every key present."""

import json

import pytest

pytest.importorskip("torch")

from dentnav.cli import main


def test_bench_recognizer_keys(capsys):
    assert (
        main(["bench", "recognizer", "--json", "--frames", "8", "--seed", "3", "--views", "40"])
        == 0
    )
    data = json.loads(capsys.readouterr().out)
    for side in ("neural", "geometric"):
        b = data[side]
        for key in ("class_accuracy", "rotation_error_deg_median", "rotation_error_deg_p95",
                    "rotation_error_deg_per_axis", "us_per_marker"):  # fmt: skip
            assert key in b, (side, key)
        assert set(b["rotation_error_deg_per_axis"]) == {"x", "y", "z"}
        assert 0.0 <= b["class_accuracy"] <= 1.0 and b["us_per_marker"] > 0
    assert "raw_rotation_error_deg_median" in data["neural"]
    mono = data["monocular"]
    assert mono["position_error_mm_median"] > 0 and "expected_depth_sigma_mm_median" in mono
    for side in ("neural", "geometric", "monocular"):
        assert set(data[side]["one_led_hidden"]) == {"class_accuracy", "frames"}
    sv = data["single_view_one_led_hidden"]
    assert set(sv["by_tilt_deg"]) == {"0-30", "30-45", "45-60"}
    assert 0.0 <= sv["ml_class_accuracy"] <= 1.0 and 0.0 <= sv["twinned_fraction"] <= 1.0


def test_bench_recognizer_bad_frames(capsys):
    assert main(["bench", "recognizer", "--frames", "0"]) == 2
    assert "--frames" in capsys.readouterr().err
    assert main(["bench", "recognizer", "--views", "3"]) == 2
    assert "--views" in capsys.readouterr().err
