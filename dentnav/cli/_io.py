"""Helpers shared by the CLI commands: JSON output, argument parsing in mm, a plan's CT."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from planning.atomic import jsonable
from planning.errors import InputError

if TYPE_CHECKING:  # pragma: no cover
    from planning.ct import CTVolume
    from planning.plan import ImplantPlan


def emit_json(obj: Any) -> None:
    """Print ``obj`` as one JSON document on stdout."""
    json.dump(jsonable(obj), sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def parse_vector_mm(text: str, field: str, n: int = 3) -> np.ndarray:
    """Parse ``"x,y,z"`` (millimetres) into a vector in metres."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise InputError(
            field=field, value=text, expected=f"{n} comma-separated numbers in mm"
        ) from None
    if len(values) != n or not np.all(np.isfinite(values)):
        raise InputError(
            field=field, value=text, expected=f"{n} comma-separated finite numbers in mm"
        )
    return np.asarray(values) / 1000.0


def plan_ct(
    plan: ImplantPlan, plan_path: str | Path, ct: str | None, flag: str = "--ct"
) -> tuple[CTVolume | None, str | None]:
    """The CT a plan's implants must lie in, and a note when there is none.

    ``ct`` (the value of ``flag``) when given, else the plan's own ``ct.path`` relative to
    the plan file when that directory exists.  A CT whose series UID is not the plan's is
    refused (:class:`InputError`).
    """
    from planning.dicom import read_dicom_series

    if ct:
        volume, where = read_dicom_series(ct), flag
    elif not plan.ct.path:
        return (
            None,
            "the plan names no CT (ct.path): implant placement checked against the fiducials only",
        )
    else:
        path = Path(plan_path).parent / plan.ct.path
        if not path.is_dir():
            return None, (
                f"the plan's CT {path} not found: implant placement checked against the "
                f"fiducials only ({flag} DIR to give it)"
            )
        volume, where = read_dicom_series(path), "the plan's ct.path"
    if plan.ct.series_uid and plan.ct.series_uid != volume.series_uid:
        raise InputError(
            field=where,
            value=f"series {volume.series_uid}",
            expected=f"the plan's CT series {plan.ct.series_uid}",
        )
    return volume, None
