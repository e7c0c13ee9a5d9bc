"""A campaign's histograms: one PNG for both campaigns, tolerant of missing figures
(planning.outcome_plot)."""

from __future__ import annotations

from planning.outcome_plot import PANELS, histogram_png

PNG = b"\x89PNG\r\n\x1a\n"


def _summary(n: int) -> dict:
    rows = [
        {"deviation": {"entry_mm": 0.1 * i, "apex_mm": 0.2 * i, "angle_deg": 0.5, "depth_mm": 0.0}}
        for i in range(n)
    ]
    out = {"trials": n, "per_trial": [*rows, {"error": "refused", "deviation": None}]}
    for key in PANELS:
        out[f"{key}_mean"], out[f"{key}_p95"] = 0.3, 0.5
    return out


def test_a_summary_draws_as_a_png():
    assert histogram_png(_summary(6), "a campaign")[:8] == PNG


def test_no_trials_and_no_figures_still_draw():
    assert histogram_png({"trials": 0}, "empty")[:8] == PNG
    partial = _summary(3)
    del partial["entry_mm_p95"]
    partial["per_trial"][0]["deviation"]["apex_mm"] = None
    assert histogram_png(partial, "partial")[:8] == PNG
