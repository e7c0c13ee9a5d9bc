"""The error budget's ablation, shared by the freehand and the robot campaigns.

The campaign is re-run on the same seeds with each error source of the model switched off
alone (:meth:`~navigation.sim.error_model.ErrorModel.without`), then with all off
(:meth:`~navigation.sim.error_model.ErrorModel.ideal`).  What a source adds to a mean figure
is the all-on mean less its switched-off mean: the seeds are the same, so the difference is
the source's, not chance's (up to the interaction of the sources: the rows need not add up to
all-on − all-off).  Figures in file units (mm, degrees), the keys of
:func:`planning.outcome.summarize`, and where the campaign measures them the trust figures
of :data:`BUDGET_TRUST` (what is shown or served against the truth), so that a display goal
out of reach names its source as an accuracy goal does.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from types import MappingProxyType
from typing import Any, NamedTuple

from navigation.sim.error_model import ErrorModel
from planning.outcome import HoleDeviation, summarize

#: The mean figures the budget reports per source.
BUDGET_MEANS = ("entry_mm_mean", "apex_mm_mean", "angle_deg_mean", "depth_mm_mean")
#: The trust figures the budget reports per source when the run gives them: the displayed
#: (freehand) or served (robot) tip against the true tip over all guidance frames [mm].
BUDGET_TRUST = ("display_error_mm_mean", "display_error_mm_p95")


class AblationRun(NamedTuple):
    """One ablation model's trials: the drilled holes, and its trust figures
    (:data:`BUDGET_TRUST` keys; empty when the campaign does not measure them)."""

    deviations: Sequence[HoleDeviation]
    trust: Mapping[str, float] = MappingProxyType({})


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
    deviations: Mapping[str, Sequence[HoleDeviation]],
    all_on: Mapping[str, Any],
    trust: Mapping[str, Mapping[str, float]] | None = None,
) -> dict[str, dict[str, float]]:
    """The budget from each ablation model's holes (:func:`ablation_models`' names →
    deviations): ``{source: {mean: all-on − source off}}``, ``all_on`` (from the campaign's
    summary with every source on) and ``all_off``.  ``trust`` (names → :data:`BUDGET_TRUST`
    figures) adds those figures to the rows where ``all_on`` has them too."""
    trust = trust or {}
    extra = [k for k in BUDGET_TRUST if k in all_on]
    on = {k: float(all_on[k]) for k in (*BUDGET_MEANS, *extra)}

    def off(name: str) -> dict[str, float]:
        row = mean_figures(deviations.get(name, ()))
        got = trust.get(name, {})
        return row | {k: float(got[k]) for k in extra if k in got}

    out: dict[str, dict[str, float]] = {}
    for name in deviations:
        if name != "all_off":
            row = off(name)
            out[name] = {k: on[k] - row[k] for k in on if k in row}
    out["all_on"] = on
    out["all_off"] = off("all_off")
    return out


def ablation(
    run: Callable[[ErrorModel], Sequence[HoleDeviation] | AblationRun],
    errors: ErrorModel,
    all_on: Mapping[str, Any],
    sources: Iterable[str],
) -> dict[str, dict[str, float]]:
    """``{source: {mean: all-on − source off}}`` for each of ``sources`` (names of
    ``ABLATABLE`` / ``ROBOT_ABLATABLE``), plus ``all_on`` (from ``all_on``, the campaign's
    summary with every source on) and ``all_off`` (every source off).  ``run(model)`` runs the
    campaign's trials under ``model`` and returns the drilled holes' deviations, or an
    :class:`AblationRun` with the trust figures too."""
    runs = {name: run(m) for name, m in ablation_models(errors, sources).items()}
    done = {k: r if isinstance(r, AblationRun) else AblationRun(r) for k, r in runs.items()}
    return budget_rows(
        {k: r.deviations for k, r in done.items()}, all_on, {k: r.trust for k, r in done.items()}
    )


__all__ = [
    "BUDGET_MEANS",
    "BUDGET_TRUST",
    "AblationRun",
    "ablation",
    "ablation_models",
    "budget_rows",
    "mean_figures",
]
