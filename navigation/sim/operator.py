"""The simulated operator: performs the procedure of a case in the simulated world, from the
outside of the product code.

For each step it moves the instruments as a hand would (:mod:`navigation.sim.motions`),
renders the stereo frames of the :class:`~navigation.sim.world.SimWorld`, tracks them with
the real :class:`~navigation.tracking.tracker.Tracker`, and feeds the tracking results and
its operator events (:mod:`navigation.procedure.events`) to a
:class:`~navigation.procedure.session.ProcedureSession`, which computes and saves every
result.  The session would take the same events from a person and frames from a camera.

Its policies are a careful operator's: a refused or *poor* pivot is redone with the next
(wider) spread of :attr:`OperatorConfig.pivot_spreads`; a registration refused for its FRE
is followed by re-digitizing the worst fiducial, once.  Resumable: :meth:`SimulatedOperator.run`
starts at ``case.next_step`` and continues the simulated clock from the case's last
``t_end_s``.  :meth:`SimulatedOperator.perform` does one step (``dentnav case step --source
sim``).  Its hands (motions and frames, step by step): :mod:`navigation.sim.operator_hands`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol

from navigation.guidance.chain import TransformChain
from navigation.procedure import events as ev
from navigation.procedure.config import ProcedureConfig
from navigation.procedure.runner import chain_from_case
from navigation.procedure.session import CALIBRATE, RECOGNISE, ProcedureSession
from navigation.sim.motions import Tremor
from navigation.sim.operator_hands import OperatorHands
from planning.case import Case
from planning.errors import InputError
from planning.patient import PatientInfo
from planning.procedure import StepSpec


@dataclass(frozen=True)
class OperatorConfig:
    """How the simulated operator works.

    Attributes:
        fps: camera rate [Hz]; stray: stray reflections per image.
        pivot_duration: one pivot [s]; pivot_spreads: the spread of attempt 1, 2, … [rad]
            (a refused or poor calibration is retried with the next one).
        pivot_slip: the tip leaves the divot by this much during the first attempt [m]
            (0: no fault).
        spin_duration [s], spin_angle [rad]: the sleeve spin of the handpiece (drill axis).
        digitize_settle: approach of the bead before the pedal [s].
        fle: RMS localisation error of the digitizer tip on a bead [m].
        tremor: hand tremor while holding an instrument; seed: operator randomness.
    """

    fps: float = 48.0
    stray: int = 2
    pivot_duration: float = 2.5
    pivot_spreads: tuple[float, ...] = (math.radians(32.0), math.radians(38.0), math.radians(44.0))
    pivot_slip: float = 0.0
    spin_duration: float = 1.25
    spin_angle: float = math.radians(40.0)
    digitize_settle: float = 0.3
    fle: float = 0.15e-3
    tremor: Tremor = field(default_factory=Tremor)
    seed: int = 0

    def __post_init__(self) -> None:
        def need(ok: bool, name: str, expected: str) -> None:
            if not ok:
                raise InputError(field=f"OperatorConfig.{name}", value=getattr(self, name),
                                 expected=expected)  # fmt: skip

        need(math.isfinite(self.fps) and 10.0 <= self.fps <= 500.0, "fps", "10–500 Hz")
        need(isinstance(self.stray, int) and 0 <= self.stray <= 50, "stray", "an integer 0–50")
        need(len(self.pivot_spreads) >= 1 and all(0 < a < math.radians(60) for a in
             self.pivot_spreads), "pivot_spreads", "1 or more spreads in (0, 60°) [rad]")  # fmt: skip
        for name in ("pivot_duration", "spin_duration"):
            need(math.isfinite(getattr(self, name)) and getattr(self, name) > 0, name, "> 0")
        for name in ("pivot_slip", "digitize_settle", "fle", "spin_angle"):
            need(math.isfinite(getattr(self, name)) and getattr(self, name) >= 0, name, "≥ 0")

    @classmethod
    def quick(cls, **changes: Any) -> OperatorConfig:
        """Shorter motions for tests and the ``--quick`` demo (about half the frames)."""
        base = {"pivot_duration": 1.25, "spin_duration": 0.6, "digitize_settle": 0.15}
        return cls(**{**base, **changes})


class Bar(Protocol):
    """What the operator needs of a progress bar (``tqdm`` fits)."""

    def update(self, n: int = 1) -> object: ...
    def close(self) -> None: ...


class _NoBar:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


class ProcedureOutcome(NamedTuple):
    """What :meth:`SimulatedOperator.run` did: the steps it ran (in order), the ones it found
    done, every step result (from the case), whether the procedure is complete, the chain of
    eq. 1 (``None`` until complete) and the simulated time at the end [s]."""

    ran: tuple[str, ...]
    skipped: tuple[str, ...]
    results: dict[str, dict[str, Any]]
    complete: bool
    chain: TransformChain | None
    t_end: float


class SimulatedOperator:
    """Performs the procedure of ``case`` in ``world`` (module docstring).

    Args:
        case: the patient case (with its plan); results are written to it.
        world: a :class:`navigation.sim.world.SimWorld`.
        config: how the operator moves; procedure: how strict the steps are.
        patient: patient information for step 2 (default: an anonymous phantom record).
        bar: ``bar(description, total) -> Bar``, a progress bar per step (e.g. ``tqdm``).
        on_step: called with ``(spec, result)`` after each step it ran is saved.
        on_skip: called with ``(spec, result)`` for each step found done, in procedure order.
    """

    def __init__(
        self,
        case: Case,
        world: Any,
        config: OperatorConfig | None = None,
        procedure: ProcedureConfig | None = None,
        *,
        patient: PatientInfo | None = None,
        bar: Callable[[str, int], Bar] | None = None,
        on_step: Callable[[StepSpec, dict[str, Any]], None] | None = None,
        on_skip: Callable[[StepSpec, dict[str, Any]], None] | None = None,
    ) -> None:
        self.case, self.cfg = case, config or OperatorConfig()
        self.session = ProcedureSession(
            case, world.markers, procedure or ProcedureConfig(seed=self.cfg.seed),
            clock=lambda: self.hands.t,
        )  # fmt: skip
        self.hands = OperatorHands(world, case, self.cfg, self.session.last_t)
        self.patient = patient or PatientInfo(
            "PHANTOM-0001", notes="synthetic jaw phantom (dentnav simulation)"
        )
        self.bar = bar or (lambda desc, total: _NoBar())
        self.on_step, self.on_skip = on_step, on_skip

    def run(self, stop_after: str | None = None) -> ProcedureOutcome:
        """Perform from ``case.next_step`` to the end (or through ``stop_after``)."""
        steps = self.case.procedure.steps
        if stop_after is not None:
            self.case.procedure.spec(stop_after)  # validates the id
        skipped = tuple(s.id for s in steps if self.session.done(s.id))
        ran: list[str] = []
        reported: set[str] = set()

        def report_done_before(upto: int) -> None:  # the steps found done, in order
            for s in steps[:upto]:
                if s.id in skipped and s.id not in reported and self.on_skip is not None:
                    self.on_skip(s, self.case.result(s.id))
                reported.add(s.id)

        while (spec := self.case.next_step) is not None:
            report_done_before(steps.index(spec))
            result = self.perform(spec)
            ran.append(spec.id)
            reported.add(spec.id)
            if self.on_step is not None:
                self.on_step(spec, result)
            if spec.id == stop_after:
                break
        if self.case.next_step is None:
            report_done_before(len(steps))
        complete = self.case.next_step is None
        results = {s: dict(r) for s, r in self.case.state.results.items()}
        chain = chain_from_case(self.case) if complete else None
        return ProcedureOutcome(tuple(ran), skipped, results, complete, chain, self.hands.t)

    def perform(self, spec: StepSpec) -> dict[str, Any]:
        """Perform one step (its motions, frames and events); returns the saved result."""
        h, sid, session = self.hands, spec.id, self.session
        if sid == "install_patient_marker":
            p = session.handle(ev.InstallPatientMarker("stent clamp"))
        elif sid == "patient_information":
            p = session.handle(ev.EnterPatient(self.patient))
        elif sid.startswith("recognise_"):
            role = next(r for r, s in RECOGNISE.items() if s == sid)
            p = h.recognise(session, role, spec.number, self.bar)
        elif sid.startswith("calibrate_"):
            role = next(r for r, s in CALIBRATE.items() if s == sid)
            p = h.calibrate(session, role, spec.number, self.bar)
        elif sid.startswith("digitize_plm"):
            index = int(sid.removeprefix("digitize_plm"))
            p = h.digitize(session, index, spec.number, self.bar)
        else:
            p = session.handle(ev.AcceptRegistration())
            if p.redo is not None:  # re-digitize the worst fiducial once, then accept again
                self.perform(self.case.procedure.spec(p.redo))
                p = session.handle(ev.AcceptRegistration())
        if p.done is None or p.done.id != sid:
            raise InputError(field=f"step {spec.number} {sid}", value=p.waiting,
                             expected="the step completed by the simulated operator")  # fmt: skip
        return p.result


__all__ = ["Bar", "OperatorConfig", "ProcedureOutcome", "SimulatedOperator"]
