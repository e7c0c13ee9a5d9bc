"""navigation.sim.ablation: each source off alone on the same seeds, then all off."""

import math

import numpy as np
import pytest

from navigation.sim.ablation import (
    BUDGET_MEANS,
    BUDGET_TRUST,
    AblationRun,
    ablation,
    ablation_models,
    budget_rows,
    mean_figures,
)
from navigation.sim.error_model import ABLATABLE, ErrorModel
from planning.outcome import HoleDeviation


def _dev(entry_mm: float) -> HoleDeviation:
    e = entry_mm * 1e-3
    return HoleDeviation(e, 2 * e, math.radians(entry_mm), -e, e, e, False,
                         np.zeros(3), np.zeros(3), 0.01, 0.01)  # fmt: skip


def test_each_source_gets_what_it_adds_and_the_ideal_row_is_all_off():
    def run(model: ErrorModel) -> list[HoleDeviation]:
        # a toy campaign: the entry error grows with the centroid noise and the LED error
        base = 0.1 + model.centroid_noise_px + 2.0 * model.led_position_error_mm
        return [_dev(base), _dev(base + 0.2)]

    real = ErrorModel.realistic()
    on = mean_figures(run(real))
    out = ablation(run, real, on, ABLATABLE)
    assert set(out) == {*ABLATABLE, "all_on", "all_off"}
    assert out["centroid_noise"]["entry_mm_mean"] == pytest.approx(0.1)
    assert out["led_manufacturing"]["entry_mm_mean"] == pytest.approx(0.1)
    assert out["led_manufacturing"]["apex_mm_mean"] == pytest.approx(0.2)
    assert out["tool_axis"]["entry_mm_mean"] == pytest.approx(0.0, abs=1e-12)
    assert out["all_off"]["entry_mm_mean"] == pytest.approx(0.2)
    assert out["all_on"] == pytest.approx(on)
    assert set(out["all_on"]) == set(BUDGET_MEANS)


def test_no_holes_give_nan_means():
    assert all(math.isnan(v) for v in mean_figures([]).values())


def test_the_freehand_campaign_ablates_its_sources_on_the_same_seeds(monkeypatch):
    import navigation.sim.campaign as campaign

    seen = []

    class Fake:  # a trial whose displayed tip is off by 2 × the centroid noise [mm]
        def __init__(self, errors: ErrorModel) -> None:
            self.deviation = _dev(0.1 + 3.0 * errors.digitization_error_mm)
            self.shown = 1e-3 * (0.1 + 2.0 * errors.centroid_noise_px)

        def tracking_error(self):
            return np.full(4, self.shown)

        def entry_covered(self):
            return True

        def coverage_95(self):
            return 1.0

    def fake_trial(seed, trial, *, errors, **kw):
        seen.append((seed, trial))
        return Fake(errors)

    monkeypatch.setattr(campaign, "run_trial", fake_trial)
    real = ErrorModel.realistic()
    on = mean_figures([_dev(0.1 + 3.0 * real.digitization_error_mm)])
    on |= campaign._trust([Fake(real)])
    out = campaign._ablation(5, 2, real, on, {})
    assert out["digitization"]["entry_mm_mean"] == pytest.approx(0.3)
    assert out["centroid_noise"]["entry_mm_mean"] == pytest.approx(0.0, abs=1e-12)
    # the display error's share is the centroid noise's alone
    shown = 2.0 * real.centroid_noise_px
    assert out["centroid_noise"]["display_error_mm_mean"] == pytest.approx(shown)
    assert out["digitization"]["display_error_mm_p95"] == pytest.approx(0.0, abs=1e-12)
    assert out["all_off"]["display_error_mm_mean"] == pytest.approx(0.1)
    assert set(seen) == {(5, 0), (5, 1)} and len(seen) == 2 * (len(ABLATABLE) + 1)


def test_the_models_run_at_once_give_the_same_rows():
    real = ErrorModel.realistic()
    models = ablation_models(real, ("centroid_noise", "digitization"))
    assert set(models) == {"centroid_noise", "digitization", "all_off"}
    assert models["digitization"].digitization_error_mm == 0.0
    assert models["all_off"] == ErrorModel.ideal()
    holes = {name: [_dev(0.1 + m.centroid_noise_px)] for name, m in models.items()}
    rows = budget_rows(holes, mean_figures([_dev(0.2)]))
    assert rows["centroid_noise"]["entry_mm_mean"] == pytest.approx(0.1)
    assert rows["digitization"]["entry_mm_mean"] == pytest.approx(0.0, abs=1e-12)
    assert rows["all_off"]["entry_mm_mean"] == pytest.approx(0.1)


def test_trust_rows_only_where_all_on_has_them():
    holes = {"centroid_noise": [_dev(0.1)], "all_off": [_dev(0.1)]}
    trust = {"centroid_noise": {"display_error_mm_mean": 0.3}, "all_off": {}}
    on = mean_figures([_dev(0.2)]) | {"display_error_mm_mean": 0.5}
    rows = budget_rows(holes, on, trust)
    assert rows["centroid_noise"]["display_error_mm_mean"] == pytest.approx(0.2)
    assert "display_error_mm_p95" not in rows["centroid_noise"]  # all_on has no p95
    assert "display_error_mm_mean" not in rows["all_off"]  # that run gave none
    assert set(budget_rows(holes, mean_figures([_dev(0.2)]), trust)["all_on"]) == set(BUDGET_MEANS)


def test_a_run_may_return_its_trust_figures():
    real = ErrorModel.realistic()

    def run(model: ErrorModel) -> AblationRun:
        shown = 0.2 + model.centroid_noise_px
        return AblationRun([_dev(0.1)], dict.fromkeys(BUDGET_TRUST, shown))

    on = mean_figures([_dev(0.1)]) | dict.fromkeys(BUDGET_TRUST, 0.2 + real.centroid_noise_px)
    out = ablation(run, real, on, ("centroid_noise", "digitization"))
    assert out["centroid_noise"]["display_error_mm_p95"] == pytest.approx(real.centroid_noise_px)
    assert out["digitization"]["display_error_mm_mean"] == pytest.approx(0.0, abs=1e-12)
