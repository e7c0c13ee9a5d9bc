"""``dentnav bench tracking --json``: a tiny run, every key present, the accuracy at the worlds'
noise consistent with itself."""

import json
import math

from dentnav.cli import main


def test_bench_tracking_keys(capsys):
    assert main(["bench", "tracking", "--json", "--frames", "4", "--repeats", "1"]) == 0
    data = json.loads(capsys.readouterr().out)
    for key in ("pairs_per_s", "floor_ratio", "identified_fraction", "position_error_mm_rms",
                "rotation_error_deg_rms", "wrong_poses", "stages_ms", "numpy_call_us"):  # fmt: skip
        assert key in data, key
    assert data["pairs_per_s"] > 0 and data["floor_ratio"] > 1
    assert data["kernels"] in ("numba", "numpy")
    assert 0.0 <= data["identified_fraction"] <= 1.0 and data["wrong_poses"] == 0
    for row in ("markers_12", "stray_50"):
        assert data["scaling"][row]["time_ratio"] > 0
    assert set(data["meets_targets"]) == {"pairs_per_s", "floor_ratio", "scaling", "scaling_ratio"}
    # the live figures run tracked in windows; 12 markers with 50 strays against 3 with none
    assert 0.0 <= data["windowed_fraction"] <= 1.0 and data["scaling_ratio"] > 0
    for row in ("markers_12_stray_50", "markers_3_stray_0"):
        assert data["scaling"][row]["ms_per_pair"] > 0
    assert data["acquisition"]["ms_per_pair"] > 0 and data["acquisition"]["wrong_poses"] == 0
    cpu = data["cpu"]  # the same figures from the thread's CPU time
    assert cpu["pairs_per_s"] > 0 and cpu["floor_ratio"] > 1
    assert set(cpu["scaling_time_ratio"]) == {"markers_12", "stray_50"}
    assert cpu["scaling_ratio"] > 0
    # where a live pair's time goes: frames tracked in windows (their detection) and searched in full
    assert set(cpu["live_stages_ms"]) == {"windowed_frame", "windows_blobs", "full_frame"}
    assert all(v >= 0 for v in cpu["live_stages_ms"].values())
    # the accuracy is measured at the 0.1 px the worlds use, not on a noiseless bench camera
    assert data["centroid_noise_px"] == 0.1 and data["lever_arm_mm"] == 100.0
    pos, rot, tip = (data[k] for k in ("position_error_mm_rms", "rotation_error_deg_rms",
                                        "tip_error_mm_rms"))  # fmt: skip
    assert 0.03 < pos < 1.5 and 0.05 < rot < 3.0
    # Minkowski: |e_tip| ≤ |e_pos| + θ·|p_tip| with |p_tip| ≤ 100 mm + the LED centroid (≤ 50 mm)
    assert tip <= pos + math.radians(rot) * 150.0 + 1e-9
