"""Histograms of a campaign's drilled holes: the entry, apex, angle and depth deviations (PNG).

Both accuracy campaigns — freehand (``dentnav campaign --mode freehand``) and robot-held
(:func:`robot.sim.campaign.write_campaign`) — measure every hole the same way
(:func:`planning.outcome.measure_hole`) and summarise them the same way
(:func:`planning.outcome.summarize`); :func:`histogram_png` draws that summary's per-trial
deviations (``per_trial[i]["deviation"]``, file units: mm, degrees) in four panels, each with
the mean and the 95th percentile, the depth panel with the depth stop (+0.1 mm).
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from typing import Any

#: The panels: summary key → axis label.
PANELS = {
    "entry_mm": "entry deviation [mm]",
    "apex_mm": "apex deviation [mm]",
    "angle_deg": "angular deviation [°]",
    "depth_mm": "depth deviation [mm] (+ = deeper)",
}


def histogram_png(summary: Mapping[str, Any], title: str) -> bytes:
    """The four histograms of ``summary`` (a campaign's: :func:`planning.outcome.summarize`'s
    keys and ``per_trial``) as PNG bytes, under ``title``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = [r.get("deviation") for r in summary.get("per_trial", []) if r.get("deviation")]
    fig = Figure(figsize=(10, 6.5), dpi=100)
    FigureCanvasAgg(fig)
    for k, (key, label) in enumerate(PANELS.items()):
        ax = fig.add_subplot(2, 2, k + 1)
        values = [float(r[key]) for r in rows if r.get(key) is not None]
        if values:
            ax.hist(values, bins=max(5, min(30, len(values) // 2 + 1)), color="#3b7dd8",
                    edgecolor="white")  # fmt: skip
        mean = summary.get(f"{key}_mean")
        p95 = summary.get(f"{key}_p95")
        if key != "depth_mm" and mean is not None:
            ax.axvline(mean, color="k", lw=1.2, label=f"mean {mean:.2f}")
            if p95 is not None:
                ax.axvline(p95, color="#d83b3b", lw=1.2, ls="--", label=f"p95 {p95:.2f}")
            ax.legend(fontsize=8)
        if key == "depth_mm":
            ax.axvline(0.1, color="#d83b3b", lw=1.2, ls="--", label="depth stop +0.1 mm")
            ax.legend(fontsize=8)
        ax.set_xlabel(label)
        ax.set_ylabel("trials")
    fig.suptitle(title)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


__all__ = ["PANELS", "histogram_png"]
