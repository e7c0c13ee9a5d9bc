"""Output of the marker design check (:func:`navigation.markers.design.check_designs`):
a human-readable report (:func:`format_check`, tables in mm) and a JSON-ready dict
(:func:`check_to_dict`, lengths in mm).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from navigation.markers.design_types import DesignCheck


def _mm(x: float) -> str:
    return "—" if not np.isfinite(x) else f"{x * 1e3:.2f}"


def format_check(check: DesignCheck) -> str:
    """Human-readable report (tables, mm)."""
    cfg = check.config
    out = [f"Marker designs: {len(check.designs)}"]
    head = f"{'design':<10} {'LEDs':>4} {'planar':>6} {'seg.gap mm':>10} {'dup.seg':>7}"
    for h in range(cfg.max_hidden + 1):
        head += f" {f'{h} hidden':>9}"
    out += ["", head, "-" * len(head)]
    for r in check.designs:
        row = (
            f"{r.name:<10} {r.n_leds:>4} {'yes' if r.planar else 'no':>6} "
            f"{_mm(r.min_segment_gap):>10} {r.duplicate_segments:>7}"
        )
        for ok, n in r.views:
            row += f" {f'{ok}/{n}':>9}"
        out.append(row)
    out.append("")
    for r in check.designs:
        out.append(f"  {r.name}: {r.verdict}")
    if check.pairs:
        head = f"{'pair':<18} {'sig.gap':>8} {'full':>7} {'no-facing':>9}"
        for h in range(1, cfg.max_hidden + 1):
            head += f" {f'{h} hidden':>9}"
        out += [
            "",
            f"Pairs (best rigid-fit RMS in mm; — = more than {cfg.safe_rms_m * 1e3:g} mm):",
            head,
            "-" * len(head),
        ]
        for p in check.pairs:
            row = (
                f"{p.a + ' / ' + p.b:<18} {_mm(p.signature_gap):>8} {_mm(p.full_rms):>7} "
                f"{_mm(p.full_rms_any):>9}"
            )
            for x in p.hidden_rms:
                row += f" {_mm(x):>9}"
            out.append(row)
        out.append("")
        for p in check.pairs:
            out.append(f"  {p.a} / {p.b}: {p.verdict}")
    confusions = [c for r in check.designs for c in r.confusions]
    if confusions:
        out += ["", "Ambiguous views (visible LEDs fit another design or pose):"]
        for c in confusions:
            hidden = ",".join(str(i) for i in c.hidden) or "none"
            what = "itself in another pose" if c.design == c.other else c.other
            out.append(
                f"  {c.design} with LED(s) {hidden} hidden looks like {what} (RMS {_mm(c.rms)} mm)"
            )
    out += [
        "",
        "Note: identification needs 4 LEDs for a pose by default; 3-LED views counted as",
        "identifiable here are used only with IdentifyConfig(min_leds=3).",
        "",
        f"Verdict: {check.verdict}",
    ]
    return "\n".join(out)


def check_to_dict(check: DesignCheck) -> dict[str, Any]:
    """JSON-ready form (lengths in mm; ``None`` = no fit under ``safe_rms_mm``)."""

    def mm(x: float) -> float | None:
        return None if not np.isfinite(x) else round(x * 1e3, 4)

    cfg = check.config
    return {
        "verdict": check.verdict,
        "ambiguous": check.ambiguous,
        "config": {
            "confusable_rms_mm": cfg.confusable_rms_m * 1e3,
            "safe_rms_mm": cfg.safe_rms_m * 1e3,
            "segment_gap_mm": cfg.segment_gap_m * 1e3,
            "max_hidden": cfg.max_hidden,
        },
        "designs": [
            {
                "name": r.name,
                "n_leds": r.n_leds,
                "planar": r.planar,
                "mirror_poses": r.mirror_poses,
                "unresolved_poses": r.unresolved_poses,
                "segments_mm": [round(float(s) * 1e3, 4) for s in r.segments],
                "min_segment_gap_mm": mm(r.min_segment_gap),
                "duplicate_segments": r.duplicate_segments,
                "views": [
                    {"hidden": h, "identifiable": ok, "total": n}
                    for h, (ok, n) in enumerate(r.views)
                ],
                "degenerate_views": [list(d) for d in r.degenerate],
                "fragile_views": [list(d) for d in r.fragile],
                "ambiguous_views": [
                    {"hidden": list(c.hidden), "looks_like": c.other, "rms_mm": mm(c.rms)}
                    for c in r.confusions
                ],
                "verdict": r.verdict,
            }
            for r in check.designs
        ],
        "pairs": [
            {
                "a": p.a,
                "b": p.b,
                "signature_gap_mm": mm(p.signature_gap),
                "full_rms_mm": mm(p.full_rms),
                "full_rms_no_facing_mm": mm(p.full_rms_any),
                "hidden_rms_mm": [mm(x) for x in p.hidden_rms],
                "confusable_views": list(p.confusable_views),
                "verdict": p.verdict,
            }
            for p in check.pairs
        ],
    }


__all__ = ["check_to_dict", "format_check"]
