"""The intraoperative procedure of the paper (IV) as an explicit state machine.

Steps, in the paper's order::

     1 install_patient_marker       6 calibrate_digitizer_tip     (paper eq. 3)
     2 patient_information          7 calibrate_handpiece_tip     (paper eq. 3)
     3 recognise_patient_marker     8..   digitize_plm1..plmN     (paper eq. 2)
     4 recognise_digitizer_marker   N+8   registration            (F_reg, eq. 1)
     5 recognise_handpiece_marker   then tracking / drilling records

Each step has ``requires`` (steps that must be complete before it may run) and
``uses`` (the steps whose results it is computed from).  Completing a step again
invalidates, transitively, every step that *uses* it: a new digitizer tip
calibration invalidates the digitized PLM points and the registration; a new
handpiece calibration invalidates no step (tracking records keep the calibration
revision they were made with).  Patient information is required before the
recognition steps but used by none, so correcting a name invalidates nothing.

Step results are JSON-able dicts in file units (mm, keys ending in ``_mm``); the
navigation layer fills them, :func:`validate_result` checks their structure:

====================================  ==============================================
step                                  required keys
====================================  ==============================================
recognise_*_marker                    ``marker`` (str, e.g. "T")
calibrate_*_tip                       ``tip_mm`` (3 numbers), ``rms_mm`` (≥ 0)
digitize_plmI                         ``point_mm`` (3 numbers, patient-marker frame)
registration                          ``T_ct_patient_mm`` (4×4, translation in mm,
                                      rigid), ``fre_mm`` (≥ 0)
record (tracking / drilling)          ``kind`` ("tracking" or "drilling")
====================================  ==============================================

Extra keys are kept.  Patient information is validated by
:class:`planning.case.PatientInfo`.
"""

from __future__ import annotations

import enum
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from planning.errors import InputError, ProcedureOrderError
from planning.se3 import from_mm, validate_transform

RECORD_KINDS = ("tracking", "drilling")
RECORD = "record"  #: pseudo-step of tracking/drilling records


class StepState(str, enum.Enum):
    PENDING = "pending"  #: never completed
    DONE = "done"  #: completed and still valid
    INVALIDATED = "invalidated"  #: completed, then a step it uses was redone


@dataclass(frozen=True)
class StepSpec:
    """One step: ``id``, ``number`` (paper numbering), ``title``, ``requires``, ``uses``."""

    id: str
    number: int
    title: str
    requires: tuple[str, ...] = ()
    uses: tuple[str, ...] = ()


class Procedure:
    """The step graph for a stent with ``n_fiducials`` points (PLM1..PLMn, paper: 3)."""

    def __init__(self, n_fiducials: int = 3) -> None:
        if (
            isinstance(n_fiducials, bool)
            or not isinstance(n_fiducials, int)
            or not (3 <= n_fiducials <= 12)
        ):
            raise InputError(field="n_fiducials", value=n_fiducials, expected="an integer 3–12")
        self.n_fiducials = n_fiducials
        plm = tuple(f"digitize_plm{i}" for i in range(1, n_fiducials + 1))
        p1, p2, p3, p4, p5, p6, p7 = (
            "install_patient_marker",
            "patient_information",
            "recognise_patient_marker",
            "recognise_digitizer_marker",
            "recognise_handpiece_marker",
            "calibrate_digitizer_tip",
            "calibrate_handpiece_tip",
        )
        specs = [
            StepSpec(p1, 1, "Install the patient marker on the stent"),
            StepSpec(p2, 2, "Enter the patient information"),
            StepSpec(p3, 3, "Recognise the patient marker", (p1, p2), (p1,)),
            StepSpec(p4, 4, "Recognise the digitizer marker", (p2,)),
            StepSpec(p5, 5, "Recognise the handpiece marker", (p2,)),
            StepSpec(p6, 6, "Tip calibration of the digitizer", (p4,), (p4,)),
            StepSpec(p7, 7, "Tip calibration of the handpiece", (p5,), (p5,)),
        ]
        specs += [
            StepSpec(s, 8 + i, f"Digitize PLM{i + 1} on the stent", (p3, p6), (p3, p6))
            for i, s in enumerate(plm)
        ]
        specs.append(
            StepSpec("registration", 8 + n_fiducials, "Paired-point registration", plm, plm)
        )
        self.steps: tuple[StepSpec, ...] = tuple(specs)
        self._by_id = {s.id: s for s in specs}
        #: what a tracking/drilling record needs
        self.record_requires: tuple[str, ...] = ("registration", p7)

    def spec(self, step: str) -> StepSpec:
        try:
            return self._by_id[step]
        except KeyError:
            raise InputError(
                field="step", value=step, expected="one of " + ", ".join(self._by_id)
            ) from None

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(s.id for s in self.steps)

    def dependents(self, step: str) -> tuple[str, ...]:
        """Every step that uses ``step``, directly or transitively, in procedure order."""
        self.spec(step)
        hit: set[str] = set()
        frontier = {step}
        while frontier:
            frontier = {s.id for s in self.steps if set(s.uses) & frontier} - hit
            hit |= frontier
        return tuple(s.id for s in self.steps if s.id in hit)

    def label(self, step: str) -> str:
        s = self.spec(step)
        return f"{s.number} {s.id}"


class ProcedureState:
    """Which steps are done, their results and revisions; enforces the order."""

    def __init__(self, procedure: Procedure) -> None:
        self.procedure = procedure
        self.state: dict[str, StepState] = dict.fromkeys(procedure.ids, StepState.PENDING)
        self.results: dict[str, dict[str, Any]] = {}
        self.revision: dict[str, int] = dict.fromkeys(procedure.ids, 0)

    def missing_for(self, requires: tuple[str, ...]) -> list[str]:
        return [
            f"{self.procedure.label(r)} ({self.state[r].value})"
            for r in requires
            if self.state[r] is not StepState.DONE
        ]

    def check_can_run(self, step: str) -> None:
        """Raise :class:`ProcedureOrderError` naming the required steps not yet done."""
        spec = self.procedure.spec(step)
        missing = self.missing_for(spec.requires)
        if missing:
            raise ProcedureOrderError(
                field=f"step {spec.number} {spec.id}",
                value="needs " + ", ".join(missing),
                expected="its required steps completed first",
            )

    def check_can_record(self) -> None:
        missing = self.missing_for(self.procedure.record_requires)
        if missing:
            raise ProcedureOrderError(
                field="tracking/drilling record",
                value="needs " + ", ".join(missing),
                expected="registration and handpiece calibration first",
            )

    def apply(self, step: str, result: Mapping[str, Any]) -> tuple[str, ...]:
        """Mark ``step`` done with ``result``; return the steps it invalidated."""
        self.check_can_run(step)
        self.state[step] = StepState.DONE
        self.results[step] = dict(result)
        self.revision[step] += 1
        invalidated = tuple(
            s for s in self.procedure.dependents(step) if self.state[s] is StepState.DONE
        )
        for s in invalidated:
            self.state[s] = StepState.INVALIDATED
        return invalidated

    @property
    def next_step(self) -> StepSpec | None:
        """The first step (in procedure order) that is not done; ``None`` when all are."""
        for s in self.procedure.steps:
            if self.state[s.id] is not StepState.DONE:
                return s
        return None

    @property
    def complete(self) -> bool:
        return self.next_step is None


# --- result validation ---------------------------------------------------------------------


def _num(d: Mapping[str, Any], key: str, path: str, minimum: float | None = None) -> None:
    v = d.get(key)
    if (
        isinstance(v, bool)
        or not isinstance(v, (int, float))
        or not math.isfinite(v)
        or (minimum is not None and v < minimum)
    ):
        raise InputError(
            field=f"{path}.{key}",
            value=v,
            expected="a finite number" + (f" ≥ {minimum:g}" if minimum is not None else ""),
        )


def _vec(d: Mapping[str, Any], key: str, path: str, n: int) -> np.ndarray:
    v = d.get(key)
    ok = (
        isinstance(v, list)
        and len(v) == n
        and all(
            not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x) for x in v
        )
    )
    if not ok:
        raise InputError(field=f"{path}.{key}", value=v, expected=f"a list of {n} finite numbers")
    return np.asarray(v, dtype=np.float64)


def validate_result(step: str, result: Any, path: str = "result") -> dict[str, Any]:
    """Check the structure of a step result (see the module table) and that it is plain
    JSON (no NaN); return a deep copy."""
    if not isinstance(result, Mapping):
        raise InputError(field=path, value=type(result).__name__, expected="a JSON object (dict)")
    try:
        copy = json.loads(json.dumps(result, allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise InputError(
            str(exc),
            field=path,
            value="not plain JSON",
            expected="str/number/bool/None/list/dict values, no NaN",
        ) from None
    if step.startswith("recognise_"):
        m = copy.get("marker")
        if not isinstance(m, str) or not m:
            raise InputError(field=f"{path}.marker", value=m, expected="the marker name (str)")
    elif step.startswith("calibrate_"):
        _vec(copy, "tip_mm", path, 3)
        _num(copy, "rms_mm", path, 0.0)
    elif step.startswith("digitize_plm"):
        _vec(copy, "point_mm", path, 3)
    elif step == "registration":
        rows = copy.get("T_ct_patient_mm")
        if not (isinstance(rows, list) and len(rows) == 4):
            raise InputError(
                field=f"{path}.T_ct_patient_mm",
                value=rows,
                expected="a 4×4 matrix (list of 4 rows), translation in mm",
            )
        T = np.stack(
            [_vec({"r": r}, "r", f"{path}.T_ct_patient_mm[{i}]", 4) for i, r in enumerate(rows)]
        )
        validate_transform(from_mm(T), f"{path}.T_ct_patient_mm")
        _num(copy, "fre_mm", path, 0.0)
    elif step == RECORD:
        if copy.get("kind") not in RECORD_KINDS:
            raise InputError(
                field=f"{path}.kind",
                value=copy.get("kind"),
                expected=" or ".join(repr(k) for k in RECORD_KINDS),
            )
    return copy
