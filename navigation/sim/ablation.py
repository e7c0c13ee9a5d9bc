"""The error budget's ablation, shared by the freehand and the robot campaigns.

The campaign is re-run on the same seeds with each error source of the model switched off
alone (:meth:`~navigation.sim.error_model.ErrorModel.without`), then with all off
(:meth:`~navigation.sim.error_model.ErrorModel.ideal`).  What a source adds to a mean figure
is the all-on mean less its switched-off mean: the seeds are the same, so the difference is
the source's, not chance's (up to the interaction of the sources: the rows need not add up to
all-on − all-off).  Figures in file units (mm, degrees), the keys of
:func:`planning.outcome.summarize`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

from navigation.sim.error_model import ErrorModel
from planning.outcome import HoleDeviation, summarize

#: The mean figures the budget reports per source.
BUDGET_MEANS = ("entry_mm_mean", "apex_mm_mean", "angle_deg_mean", "depth_mm_mean")


def mean_figures(deviations: Sequence[HoleDeviation]) -> dict[str, float]:
    """The :data:`BUDGET_MEANS` of ``deviations`` (NaN without any)."""
    s = summarize(list(deviations)) if deviations else {}
    return {k: float(s.get(k, math.nan)) for k in BUDGET_MEANS}


def ablation_models(errors: ErrorModel, sources: Iterable[str]) -> dict[str, ErrorModel]:
    """The ablation's models: each of ``sources`` → ``errors`` without it, and ``all_off`` →
    the ideal model (to run them all at once, e.g. over processes)."""
    out = {source: errors.without(source) for source in sources}
    out["all_off"] = ErrorModel.ideal()
    return out


def budget_rows(
    deviations: Mapping[str, Sequence[HoleDeviation]], all_on: Mapping[str, Any]
) -> dict[str, dict[str, float]]:
    """The budget from each ablation model's holes (:func:`ablation_models`' names →
    deviations): ``{source: {mean: all-on − source off}}``, ``all_on`` (from the campaign's
    summary with every source on) and ``all_off``."""
    on = {k: float(all_on[k]) for k in BUDGET_MEANS}
    out: dict[str, dict[str, float]] = {}
    for name, devs in deviations.items():
        if name != "all_off":
            off = mean_figures(devs)
            out[name] = {k: on[k] - off[k] for k in BUDGET_MEANS}
    out["all_on"] = on
    out["all_off"] = mean_figures(deviations.get("all_off", ()))
    return out


def ablation(
    run: Callable[[ErrorModel], Sequence[HoleDeviation]],
    errors: ErrorModel,
    all_on: Mapping[str, Any],
    sources: Iterable[str],
) -> dict[str, dict[str, float]]:
    """``{source: {mean: all-on − source off}}`` for each of ``sources`` (names of
    ``ABLATABLE`` / ``ROBOT_ABLATABLE``), plus ``all_on`` (from ``all_on``, the campaign's
    summary with every source on) and ``all_off`` (every source off).  ``run(model)`` runs the
    campaign's trials under ``model`` and returns the drilled holes' deviations."""
    models = ablation_models(errors, sources)
    return budget_rows({name: run(m) for name, m in models.items()}, all_on)


__all__ = ["BUDGET_MEANS", "ablation", "ablation_models", "budget_rows", "mean_figures"]
