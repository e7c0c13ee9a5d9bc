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
    on = {k: float(all_on[k]) for k in BUDGET_MEANS}
    out: dict[str, dict[str, float]] = {}
    for source in sources:
        off = mean_figures(run(errors.without(source)))
        out[source] = {k: on[k] - off[k] for k in BUDGET_MEANS}
    out["all_on"] = on
    out["all_off"] = mean_figures(run(ErrorModel.ideal()))
    return out


__all__ = ["BUDGET_MEANS", "ablation", "mean_figures"]
