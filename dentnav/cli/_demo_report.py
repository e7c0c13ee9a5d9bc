"""What ``dentnav demo`` reports and remembers: its :class:`Settings` (kept in
``demo.json`` for ``--resume``), every procedure step's figures grouped for
``report.json`` (:func:`procedure_figures`) and one terminal line per step
(:func:`describe_step`).  File units: mm, degrees.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from planning.case import Case


@dataclass(frozen=True)
class Settings:
    """What the demo runs (stored in ``demo.json`` so ``--resume`` continues the same run)."""

    out: str
    mode: str = "both"
    seed: int = 0
    trials: int = 1
    quick: bool = False
    force: bool = False
    frames: int = 40

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


_DROP = {"residuals_mm", "inliers", "T_marker_tip_mm", "T_ct_patient_mm"}


def _pick(r: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in r.items() if k not in _DROP}


def procedure_figures(case: Case, outcome: Any) -> dict[str, Any]:
    """Every step's figures from the case (mm, degrees), grouped as the report shows them."""
    res = case.state.results
    recognition = {
        role: _pick(res[f"recognise_{key}_marker"])
        for role, key in (("patient", "patient"), ("digitizer", "digitizer"), ("tool", "handpiece"))
    }
    pivot = {
        "digitizer": _pick(res["calibrate_digitizer_tip"]),
        "handpiece": _pick(res["calibrate_handpiece_tip"]),
    }
    digitized = {
        res[f"digitize_plm{i}"]["fiducial"]: _pick(res[f"digitize_plm{i}"])
        for i in range(1, case.procedure.n_fiducials + 1)
    }
    reg = dict(res["registration"])
    return {
        "steps": [
            {
                "number": s.number,
                "id": s.id,
                "title": s.title,
                "wall_s": res[s.id].get("wall_s"),
                "frames": res[s.id].get("frames_rendered"),
            }
            for s in case.procedure.steps
        ],
        "ran_now": list(outcome.ran),
        "resumed_from_case": list(outcome.skipped),
        "install_patient_marker": _pick(res["install_patient_marker"]),
        "recognition": recognition,
        "pivot": pivot,
        "digitized": digitized,
        "registration": {**_pick(reg), "T_ct_patient_mm": reg["T_ct_patient_mm"]},
        "sim_time_s": round(outcome.t_end, 3),
        "frames_rendered": sum(int(r.get("frames_rendered", 0)) for r in res.values()),
    }


def describe_step(spec: Any, r: dict[str, Any], done_before: bool = False) -> str:
    """One terminal line per completed step (``=`` for a step found done in the case)."""
    head = f"  {'=' if done_before else '✓'} {spec.number:>2} {spec.title}"
    sid = spec.id
    if sid.startswith("recognise_"):
        tail = (f"marker {r['marker']} ok in {r['consecutive_ok']} frames in a row "
                f"(frame {r['frames']}), RMS {r['rms_mm']:.3f} mm, LEDs {r['leds_used']}")  # fmt: skip
    elif sid.startswith("calibrate_"):
        n = len(r["attempts"])
        tail = (f"tip RMS {r['rms_mm']:.3f} mm, spread {r['spread_deg']:.1f}°, {r['verdict']}"
                f"{'' if n == 1 else f' after {n} attempts'}")  # fmt: skip
        if "axis_rms_deg" in r:
            tail += f"; drill axis ±{r['axis_rms_deg']:.2f}° (sleeve spin)"
    elif sid.startswith("digitize_"):
        tail = (f"{r['fiducial']} over {r['n_frames']} frames, jitter RMS "
                f"{r['jitter_rms_mm']:.2f} mm")  # fmt: skip
    elif sid == "registration":
        tail = (f"FRE {r['fre_mm']:.3f} mm, predicted TRE entry {r['tre_entry_mm']:.3f} mm, "
                f"apex {r['tre_apex_mm']:.3f} mm")  # fmt: skip
    elif sid == "install_patient_marker":
        tail = f"marker {r['marker']} on the {r['mount']}"
    else:
        tail = "recorded"
    return f"{head}: {tail}" + (" (from the case)" if done_before else "")


def load_settings(root: Path) -> tuple[Settings, list[str]]:
    """The settings and stages of a partial demo directory (``--resume``)."""
    from planning.errors import FileAccessError, FileFormatError

    path = root / "demo.json"
    if not path.is_file():
        raise FileAccessError(
            field="--resume", value=str(root), expected="a partial demo directory (with demo.json)"
        )
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        return Settings(**data["settings"]), list(data["stages"])
    except (ValueError, KeyError, TypeError) as exc:
        raise FileFormatError(f"not a demo state file ({exc})", path=path) from None


__all__ = ["Settings", "describe_step", "load_settings", "procedure_figures"]
