"""``dentnav navigate --procedure --case DIR``: the case's procedure walked from the page.

The station owns a :class:`~navigation.station.procedure.StationProcedure` on the case: the
page's operator events (the same dataclasses ``dentnav case step`` builds from its flags)
and every tracked frame go to its :class:`~navigation.procedure.session.ProcedureSession`,
which saves each step to the case as ``dentnav case step`` does.  In sim the frames come from
:class:`~navigation.sim.station_hands.StationHands`: the world of ``dentnav case step
--source sim`` (seeded, the jaw moving as :meth:`PatientMotion.typical`), the simulated
operator's motions and configuration (``--quick``: the shorter motions and windows of
``case step --quick``), the instruments doing what the page's procedure asks.  Once the
procedure is complete, the freehand navigation source takes over, and the station's
guidance becomes eq. 1 of the case — the page's registration and handpiece calibration
(:func:`guide_on_completion`).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import Any

from planning.errors import InputError


def check(args: argparse.Namespace) -> None:
    """Refuse ``--procedure`` without a case, off the sim source, or in robot mode."""
    if not getattr(args, "procedure", False):
        return
    if not args.case:
        raise InputError(field="--procedure", value="no --case",
                         expected="--case DIR, the case the steps are saved to")  # fmt: skip
    if args.source[0] != "sim" or args.mode != "freehand":
        raise InputError(field="--procedure", value=f"--source {args.source[0]} --mode {args.mode}",
                         expected="--source sim --mode freehand")  # fmt: skip


def with_procedure(args: argparse.Namespace, after: Any) -> tuple[Any, Any]:
    """``(source, procedure)`` for the station: the simulated hands (then ``after``) and the
    :class:`StationProcedure` of ``args.case``."""
    from navigation.procedure.config import ProcedureConfig
    from navigation.sim.operator import OperatorConfig
    from navigation.sim.patient_motion import PatientMotion
    from navigation.sim.station_hands import StationHands
    from navigation.sim.world import SimWorld
    from navigation.station.procedure import StationProcedure
    from planning.case import Case
    from planning.phantom import make_phantom

    check(args)
    case = Case.open(args.case)
    if case.plan is None:
        raise InputError(field="--case", value=args.case, expected="a case with a plan attached")
    seed = args.seed
    phantom = replace(make_phantom(), plan=case.plan)
    world = SimWorld.default(seed, PatientMotion.typical(seed), phantom=phantom)
    quick = bool(getattr(args, "quick", False))
    hands = OperatorConfig.quick(seed=seed) if quick else OperatorConfig(seed=seed)
    rules = ProcedureConfig.quick(seed=seed) if quick else ProcedureConfig(seed=seed)
    procedure = StationProcedure(case, world.markers, rules)
    return StationHands(world, case, procedure, hands, after=after), procedure


def guide_on_completion(state: Any, case: Any) -> Any:
    """An ``on_step`` callback that, once ``case``'s procedure is complete, makes the
    station's guidance eq. 1 of the case (:func:`~navigation.procedure.runner.chain_from_case`:
    the plan, the page's registration and handpiece calibration) instead of the simulated
    session's own calibration.  The per-frame uncertainty is then not shown (its inputs were
    that calibration's).  Applied at once to a case that is complete already."""
    from navigation.guidance.guide import Guide
    from navigation.procedure.runner import chain_from_case

    def switch(spec: Any = None, result: Any = None) -> None:
        if case.next_step is not None:
            return
        depth = float(case.plan.implant().drill_depth)
        state.navigator = None
        state.guide = Guide(chain_from_case(case), depth, max_age=state.max_age)

    switch()
    return switch


__all__ = ["check", "guide_on_completion", "with_procedure"]
