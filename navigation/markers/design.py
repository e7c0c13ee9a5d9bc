"""Marker design checker: how well a set of LED marker designs is told apart.

Paper III.A gives three 5-LED patterns with a constant 20 mm LED spacing.  Geometric
identification (:mod:`navigation.markers.identify.identifier`) can only tell markers apart by their LED
geometry, so this module asks, for every design and every view of it with up to
``max_hidden`` LEDs hidden, whether the visible LEDs could also be

* a view of **another design** (rigid fit of the visible LEDs onto any subset of the
  other design's LEDs), or
* the **same design in another pose** (a symmetry of the visible LEDs),

with an RMS below ``confusable_rms_m``.  Matches take the LED facing into account when
both designs have a normal: a fit whose normal points away from the observed marker's
(the 180° flip of a planar pattern) is not a confusion, because flipped LEDs face away
from the camera.  The same fits with facing ignored are reported too, so a pair that
is told apart *only* by facing is visible.

Facts this makes explicit: a planar pattern is congruent to its mirror image (the 180°
flip); a pattern with a mirror axis (the T, the Seven) has two poses for the same
points, resolved only by facing; on a 20 mm grid many segment lengths repeat (20, 40,
20√2 mm), against the commercial rule "segment lengths unique and ≥ 5 mm apart".

The search is exact up to ``safe_rms_m``: injective LED maps are grown LED by LED and
pruned as soon as one segment length differs by more than ``√(2m)·safe_rms_m`` (for
such a map the RMS over ``m`` LEDs exceeds ``safe_rms_m``), then fitted in batches
(:mod:`navigation.markers.congruence`, re-exported here: :func:`best_match`).  The report
and its JSON form are :mod:`navigation.markers.design_report` (re-exported here:
:func:`format_check`, :func:`check_to_dict`).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from navigation.markers.batch_fit import is_fragile
from navigation.markers.congruence import best_match, self_symmetries, signature_gap
from navigation.markers.design_report import check_to_dict, format_check
from navigation.markers.design_types import (
    DesignCheck,
    DesignCheckConfig,
    DesignReport,
    Match,
    PairReport,
)
from navigation.markers.geometry import MarkerGeometry
from planning.errors import InputError
from planning.se3 import Array

_INF = float("inf")


def _collinear(points: Array) -> bool:
    q = points - points.mean(axis=0)
    sv = np.linalg.svd(q, compute_uv=False)
    return bool(sv[1] < 0.05 * sv[0])


# --- the check --------------------------------------------------------------------------


def check_designs(
    markers: Sequence[MarkerGeometry], config: DesignCheckConfig | None = None
) -> DesignCheck:
    """Analyse how well ``markers`` are told apart (see the module docstring)."""
    cfg = config or DesignCheckConfig()
    markers = list(markers)
    if not markers:
        raise InputError(field="markers", value="[]", expected="at least one marker design")
    names = [m.name for m in markers]
    if len(set(names)) != len(names):
        raise InputError(field="markers", value=names, expected="unique marker names")
    H = cfg.max_hidden
    # confusion[(a, b)][h] = list of Match for views of a with h hidden fitting b
    pair_best: dict[tuple[int, int], list[tuple[float, float]]] = {}
    pair_conf: dict[tuple[int, int], list[int]] = {}
    reports = []
    for ia, a in enumerate(markers):
        views: list[tuple[int, int]] = []
        degenerate: list[tuple[int, ...]] = []
        fragile: list[tuple[int, ...]] = []
        confusions: list[Match] = []
        for h in range(H + 1):
            if a.n_leds - h < 3:
                views.append((0, 0))
                continue
            n_ok = n_all = 0
            for hidden in itertools.combinations(range(a.n_leds), h):
                vis = [i for i in range(a.n_leds) if i not in hidden]
                n_all += 1
                pts = a.leds[vis]
                if _collinear(pts):
                    degenerate.append(hidden)
                    continue
                if len(pts) >= 4 and is_fragile(pts):
                    fragile.append(hidden)
                confused = False
                for ib, b in enumerate(markers):
                    exclude = tuple(vis) if ib == ia else None
                    rms, rms_any, mapping = best_match(
                        pts, a.normal, b.leds, b.normal, cfg, exclude
                    )
                    if ib != ia:
                        best = pair_best.setdefault((ia, ib), [(_INF, _INF)] * (H + 1))
                        best[h] = (min(best[h][0], rms), min(best[h][1], rms_any))
                        conf = pair_conf.setdefault((ia, ib), [0] * (H + 1))
                        conf[h] += int(rms < cfg.confusable_rms_m)
                    if rms < cfg.confusable_rms_m:
                        confused = True
                        confusions.append(Match(a.name, hidden, b.name, rms, rms_any, mapping))
                n_ok += int(not confused)
            views.append((n_ok, n_all))
        mirror, unresolved = self_symmetries(a)
        segs = a.segments()
        gaps = np.abs(segs[:, None] - segs[None, :])[np.triu_indices(len(segs), 1)]
        dup = int(np.sum(gaps < cfg.segment_gap_m))
        reports.append(
            DesignReport(
                a.name,
                a.n_leds,
                a.is_planar,
                mirror,
                unresolved,
                segs,
                float(gaps.min()) if len(gaps) else _INF,
                dup,
                tuple(views),
                tuple(degenerate),
                tuple(fragile),
                tuple(confusions),
                _design_verdict(a, views, degenerate, fragile, mirror, unresolved, dup, cfg),
            )
        )
    pairs = []
    for ia, ib in itertools.combinations(range(len(markers)), 2):
        ab = pair_best.get((ia, ib), [(_INF, _INF)] * (H + 1))
        ba = pair_best.get((ib, ia), [(_INF, _INF)] * (H + 1))
        best = [(min(x[0], y[0]), min(x[1], y[1])) for x, y in zip(ab, ba)]
        conf = [
            x + y
            for x, y in zip(
                pair_conf.get((ia, ib), [0] * (H + 1)), pair_conf.get((ib, ia), [0] * (H + 1))
            )
        ]
        a, b = markers[ia], markers[ib]
        pairs.append(
            PairReport(
                a.name,
                b.name,
                signature_gap(a, b),
                best[0][0],
                best[0][1],
                tuple(x[0] for x in best[1:]),
                tuple(conf),
                _pair_verdict(best, conf, cfg),
            )
        )
    ambiguous = any(r.confusions for r in reports) or any(r.unresolved_poses for r in reports)
    return DesignCheck(tuple(reports), tuple(pairs), ambiguous, _overall(reports, cfg), cfg)


def _design_verdict(
    m: MarkerGeometry,
    views: list[tuple[int, int]],
    degenerate: list[tuple[int, ...]],
    fragile: list[tuple[int, ...]],
    mirror: int,
    unresolved: int,
    dup: int,
    cfg: DesignCheckConfig,
) -> str:
    parts = []
    ok0, n0 = views[0]
    parts.append("unique when fully visible" if ok0 == n0 else "CONFUSABLE when fully visible")
    for h, (ok, n) in enumerate(views[1:], start=1):
        if n:
            parts.append(f"{h} hidden: {ok}/{n} views identifiable")
    if degenerate:
        parts.append(f"{len(degenerate)} view(s) collinear (no pose)")
    if () in fragile:
        parts.append("FRAGILE when fully visible (pose hinges on one LED)")
    if fragile:
        parts.append(f"{len(fragile)} view(s) of ≥ 4 LEDs hinge on one LED")
    if unresolved:
        parts.append(f"{unresolved} symmetric pose(s) NOT resolvable")
    elif mirror:
        parts.append("mirror axis: two poses for the same points, resolved by LED facing")
    elif m.is_planar:
        parts.append("mirror image = its 180° flip (told apart by facing)")
    if dup:
        parts.append(f"{dup} segment pair(s) < {cfg.segment_gap_m * 1e3:g} mm apart")
    return "; ".join(parts)


def _pair_verdict(best: list[tuple[float, float]], conf: list[int], cfg: DesignCheckConfig) -> str:
    if conf[0]:
        return "CONFUSABLE when fully visible"
    parts = []
    if best[0][1] < cfg.confusable_rms_m:
        parts.append("distinct when fully visible only thanks to LED facing")
    else:
        parts.append("distinct when fully visible")
    first = next((h for h in range(1, len(conf)) if conf[h]), None)
    if first is not None:
        parts.append(
            "AMBIGUOUS with "
            + ", ".join(f"{h} hidden ({conf[h]} views)" for h in range(first, len(conf)))
        )
    else:
        marginal = [h for h in range(1, len(best)) if best[h][0] < cfg.safe_rms_m]
        if marginal:
            parts.append(f"marginal with {marginal[0]} hidden")
        elif len(best) > 1:
            parts.append(f"distinct with up to {len(best) - 1} hidden")
    return "; ".join(parts)


def _overall(reports: list[DesignReport], cfg: DesignCheckConfig) -> str:
    bad0 = [r.name for r in reports if r.views[0][0] < r.views[0][1]]
    if bad0:
        return f"AMBIGUOUS: {', '.join(bad0)} confusable even when fully visible"
    lines = []
    for h in range(1, cfg.max_hidden + 1):
        ok = sum(r.views[h][0] for r in reports if len(r.views) > h)
        n = sum(r.views[h][1] for r in reports if len(r.views) > h)
        if n and ok < n:
            lines.append(f"{n - ok}/{n} views with {h} hidden LED(s)")
    unresolved = [r.name for r in reports if r.unresolved_poses]
    if unresolved:
        lines.append(f"symmetric poses of {', '.join(unresolved)}")
    if lines:
        return (
            "distinct when fully visible; AMBIGUOUS or degenerate in "
            + "; ".join(lines)
            + " — identification reports those as ambiguous/missing, never guesses"
        )
    return f"distinct with up to {cfg.max_hidden} hidden LEDs"


__all__ = [
    "DesignCheck",
    "DesignCheckConfig",
    "DesignReport",
    "Match",
    "PairReport",
    "best_match",
    "check_designs",
    "check_to_dict",
    "format_check",
]
