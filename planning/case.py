"""The patient case on disk: plan, CT reference, patient information and every step result.

Layout (directories 0700, files 0600 — patient data, owner only)::

    CASE/case.json                   created once: case id, fiducial count, plan hash, CT ref
    CASE/plan.json                   a copy of the implant plan
    CASE/journal/000001-<step>.json  one file per completed step or record, never rewritten
    CASE/quarantine/<time>/          corrupt journal files set aside by ``open(recover=True)``

The journal is append-only: completing a step writes the next numbered entry
atomically (temp file, fsync, rename — :mod:`planning.atomic`) before the call
returns, so a crash or SIGKILL at any point loses no completed step and leaves at
worst a hidden temp file.  Each entry carries the SHA-256 of its canonical JSON;
reopening replays the entries through :class:`planning.procedure.ProcedureState`
and resumes at the first incomplete step.  A truncated or corrupted file stops
the opening with a :class:`CaseError` naming it; nothing is rewritten.  Only an
explicit ``Case.open(dir, recover=True)`` moves the corrupt entry and the ones after
it into ``quarantine/`` and continues from the last good state.

Logs carry the pseudonymous ``case_id`` only, never patient identifiers.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import secrets
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from planning import _fields as F
from planning.atomic import PRIVATE, atomic_write_json
from planning.errors import CaseError, DentnavError, FileAccessError, InputError
from planning.journal import Entry, Journal, mkdir_private, now, read_json
from planning.patient import PatientInfo
from planning.plan import CTReference, ImplantPlan
from planning.procedure import (
    RECORD,
    Procedure,
    ProcedureState,
    StepSpec,
    StepState,
    validate_result,
)
from planning.safety import require_safe
from planning.se3 import Array, from_mm

log = logging.getLogger(__name__)
SCHEMA_VERSION = 1
KIND = "dentnav.case"
CASE_FILE, PLAN_FILE, JOURNAL = "case.json", "plan.json", "journal"

__all__ = ["Case", "Entry", "StepStatus"]


@dataclass(frozen=True)
class StepStatus:
    """Where one step stands: state, how many times it was completed, the last entry."""

    spec: StepSpec
    state: StepState
    revision: int
    last_seq: int | None
    completed_at: str | None


class Case:
    """A patient case directory.  Build with :meth:`create` or :meth:`open`."""

    def __init__(self, directory: Path, meta: dict[str, Any], plan: ImplantPlan | None) -> None:
        self.directory = directory
        self.meta = meta
        self.case_id: str = meta["case_id"]
        self.procedure = Procedure(meta["n_fiducials"])
        self.state = ProcedureState(self.procedure)
        self.plan = plan
        self.journal = Journal(directory / JOURNAL, directory)
        self.warnings: list[str] = []

    # --- creating and opening -------------------------------------------------------------

    @classmethod
    def create(
        cls,
        directory: str | os.PathLike[str],
        *,
        patient: PatientInfo | None = None,
        plan: ImplantPlan | None = None,
        ct: CTReference | None = None,
        n_fiducials: int | None = None,
        override_unsafe: bool = False,
    ) -> Case:
        """Create a new case in ``directory`` (new or empty).  With ``patient`` the
        patient-information step (2) is completed at once.  A ``plan`` that violates a
        safety margin raises :class:`UnsafePlanError` unless ``override_unsafe`` (the
        override is recorded in ``case.json``)."""
        d = Path(directory)
        if plan is not None:
            require_safe(plan, override=override_unsafe)
        if (d / CASE_FILE).exists():
            raise CaseError(
                field="case directory",
                value=str(d),
                expected="a new directory (this one already holds a case; open it instead)",
            )
        if d.exists():
            if not d.is_dir():
                raise FileAccessError(field="case directory", value=str(d), expected="a directory")
            extra = [p.name for p in d.iterdir() if not p.name.startswith(".")]
            if extra:
                raise FileAccessError(
                    field="case directory",
                    value=f"{d} holds {extra[0]!r}",
                    expected="a new or empty directory",
                )
        n = len(plan.fiducials) if plan is not None else (n_fiducials or 3)
        if n_fiducials is not None and n_fiducials != n:
            raise InputError(
                field="n_fiducials",
                value=n_fiducials,
                expected=f"{n}, the plan's number of fiducials",
            )
        Procedure(n)  # validates n
        mkdir_private(d)
        mkdir_private(d / JOURNAL)
        meta: dict[str, Any] = {
            "schema_version": SCHEMA_VERSION,
            "kind": KIND,
            "case_id": "c-" + secrets.token_hex(6),
            "created": now(),
            "n_fiducials": n,
            "plan": None,
            "ct": (ct or (plan.ct if plan else CTReference())).to_dict(),
        }
        if plan is not None:
            meta["plan"] = cls._write_plan(d, plan)
        atomic_write_json(d / CASE_FILE, meta, PRIVATE)
        case = cls._load(d, recover=False)
        log.info(
            "case %s created (%d fiducials, plan %s)",
            case.case_id,
            n,
            "attached" if plan else "none",
        )
        if patient is not None:
            case.set_patient(patient)
        return case

    @staticmethod
    def _write_plan(d: Path, plan: ImplantPlan) -> dict[str, Any]:
        path = plan.save(d / PLAN_FILE, PRIVATE)
        return {
            "file": PLAN_FILE,
            "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
            "safety_overridden": not plan.check().safe,
        }

    @classmethod
    def open(cls, directory: str | os.PathLike[str], *, recover: bool = False) -> Case:
        """Open an existing case and replay its journal (see the module docstring)."""
        return cls._load(Path(directory), recover)

    @classmethod
    def _load(cls, d: Path, recover: bool) -> Case:
        meta_path = d / CASE_FILE
        if not meta_path.is_file():
            raise CaseError(
                field="case directory",
                value=str(d),
                expected=f"a dentnav case (no {CASE_FILE} found)",
            )
        meta = read_json(meta_path)
        try:
            F.check_keys(
                meta,
                "",
                ("schema_version", "kind", "case_id", "created", "n_fiducials", "plan", "ct"),
            )
            if meta["kind"] != KIND or meta["schema_version"] != SCHEMA_VERSION:
                raise CaseError(
                    field="kind/schema_version",
                    value=(meta["kind"], meta["schema_version"]),
                    expected=f"({KIND!r}, {SCHEMA_VERSION})",
                )
            Procedure(meta["n_fiducials"])
        except DentnavError as exc:
            raise CaseError(f"{meta_path}: {exc}") from None
        plan = None
        if meta["plan"] is not None:
            plan_path = d / PLAN_FILE
            try:
                raw = plan_path.read_bytes()
            except OSError:
                raise CaseError(
                    field=str(plan_path), value="missing", expected="the case's plan file"
                ) from None
            if hashlib.sha256(raw).hexdigest() != meta["plan"].get("sha256"):
                raise CaseError(
                    field=str(plan_path),
                    value="checksum mismatch",
                    expected="the plan recorded in case.json (file altered or damaged)",
                )
            try:
                plan = ImplantPlan.from_dict(json.loads(raw))
            except (DentnavError, ValueError) as exc:
                raise CaseError(f"{plan_path}: {exc}") from None
        case = cls(d, meta, plan)
        quarantined = case.journal.load(case._apply, recover)
        case.warnings = [*case.journal.warnings, *quarantined]
        for msg in quarantined:
            log.warning("case %s: %s", case.case_id, msg)
        return case

    def _apply(self, entry: Entry) -> None:
        """Replay one loaded entry; an entry that does not fit is a corrupted case."""
        try:
            if entry.step == RECORD:
                self.state.check_can_record()
                validate_result(RECORD, entry.result)
            else:
                self.procedure.spec(entry.step)
                self.state.check_can_run(entry.step)
                self.state.apply(entry.step, self._validate(entry.step, entry.result))
        except DentnavError as exc:
            raise CaseError(
                field=str(entry.file),
                value=str(exc),
                expected="an entry consistent with the journal before it",
            ) from None

    # --- writing --------------------------------------------------------------------------

    def _validate(self, step: str, result: Any) -> dict[str, Any]:
        if step == "patient_information":
            return PatientInfo.from_dict(result, "result").to_dict()
        self.procedure.spec(step)
        return validate_result(step, result)

    def complete(self, step: str, result: Mapping[str, Any] | PatientInfo | None = None) -> Entry:
        """Complete (or redo) ``step`` with ``result``; written to disk before returning.

        Raises :class:`ProcedureOrderError` when required steps are not done and
        :class:`InputError` naming the field when the result is malformed."""
        if isinstance(result, PatientInfo):
            result = result.to_dict()
        spec = self.procedure.spec(step)
        self.state.check_can_run(step)
        result = self._validate(step, {} if result is None else result)
        entry = self.journal.append(step, result, {u: self.state.revision[u] for u in spec.uses})
        invalidated = self.state.apply(step, result)
        log.info(
            "case %s: step %s completed (entry %d)%s",
            self.case_id,
            self.procedure.label(step),
            entry.seq,
            f", invalidated {', '.join(invalidated)}" if invalidated else "",
        )
        return entry

    def set_patient(self, patient: PatientInfo) -> Entry:
        """Procedure step 2."""
        return self.complete("patient_information", patient)

    def add_record(self, kind: str, data: Mapping[str, Any] | None = None) -> Entry:
        """Append a tracking or drilling record (needs registration and handpiece
        calibration); it keeps the revisions of the steps it was made with."""
        self.state.check_can_record()
        result = validate_result(RECORD, {**dict(data or {}), "kind": kind})
        revs = {s: self.state.revision[s] for s in self.procedure.record_requires}
        entry = self.journal.append(RECORD, result, revs)
        log.info("case %s: %s record (entry %d)", self.case_id, kind, entry.seq)
        return entry

    def attach_plan(self, plan: ImplantPlan, override_unsafe: bool = False) -> None:
        """Attach a plan to a case created without one (once); an unsafe plan needs
        ``override_unsafe`` as in :meth:`create`."""
        require_safe(plan, override=override_unsafe)
        if self.plan is not None:
            raise CaseError(
                field="plan", value="already attached", expected="a case without a plan"
            )
        if len(plan.fiducials) != self.procedure.n_fiducials:
            raise InputError(
                field="plan.fiducials",
                value=len(plan.fiducials),
                expected=f"{self.procedure.n_fiducials} like the case",
            )
        with self.journal.locked():
            meta = {**self.meta, "plan": self._write_plan(self.directory, plan)}
            if not meta["ct"]:
                meta["ct"] = plan.ct.to_dict()
            atomic_write_json(self.directory / CASE_FILE, meta, PRIVATE)
        self.meta, self.plan = meta, plan
        log.info("case %s: plan attached", self.case_id)

    # --- reading --------------------------------------------------------------------------

    @property
    def patient(self) -> PatientInfo | None:
        r = self.state.results.get("patient_information")
        return PatientInfo.from_dict(r) if r is not None else None

    @property
    def ct(self) -> CTReference:
        return CTReference(**self.meta["ct"])

    @property
    def next_step(self) -> StepSpec | None:
        """Where the procedure resumes: the first step not done (None when all are)."""
        return self.state.next_step

    @property
    def entries(self) -> list[Entry]:
        """Every journal entry, in order."""
        return self.journal.entries

    @property
    def records(self) -> tuple[Entry, ...]:
        return tuple(e for e in self.entries if e.step == RECORD)

    def result(self, step: str) -> dict[str, Any]:
        """The current result of a completed, still valid step."""
        spec = self.procedure.spec(step)
        if self.state.state[step] is not StepState.DONE:
            raise CaseError(
                field=f"step {spec.number} {step}",
                value=self.state.state[step].value,
                expected="a completed step",
            )
        return self.state.results[step]

    def status(self) -> list[StepStatus]:
        last: dict[str, Entry] = {e.step: e for e in self.entries}
        return [
            StepStatus(
                s,
                self.state.state[s.id],
                self.state.revision[s.id],
                last[s.id].seq if s.id in last else None,
                last[s.id].time if s.id in last else None,
            )
            for s in self.procedure.steps
        ]

    def T_ct_patient(self) -> Array:
        """The registration result in metres (pose of the patient marker in ct)."""
        return from_mm(np.asarray(self.result("registration")["T_ct_patient_mm"], dtype=float))

    def digitized_points(self) -> Array:
        """PLM1..PLMn as digitized, (n, 3) in the patient-marker frame [m]."""
        return np.stack(
            [
                np.asarray(self.result(f"digitize_plm{i}")["point_mm"]) * F.MM
                for i in range(1, self.procedure.n_fiducials + 1)
            ]
        )

    def summary(self) -> dict[str, Any]:
        """Status as plain JSON, without patient identifiers."""
        nxt = self.next_step
        kinds = [e.result.get("kind") for e in self.records]
        return {
            "case_id": self.case_id,
            "created": self.meta["created"],
            "n_fiducials": self.procedure.n_fiducials,
            "ct": self.meta["ct"],
            "plan": self.meta["plan"] is not None,
            "steps": [
                {
                    "number": s.spec.number,
                    "id": s.spec.id,
                    "title": s.spec.title,
                    "state": s.state.value,
                    "revision": s.revision,
                    "completed_at": s.completed_at,
                }
                for s in self.status()
            ],
            "next_step": None
            if nxt is None
            else {"number": nxt.number, "id": nxt.id, "title": nxt.title},
            "records": {k: kinds.count(k) for k in ("tracking", "drilling")},
            "entries": len(self.entries),
            "warnings": list(self.warnings),
        }
