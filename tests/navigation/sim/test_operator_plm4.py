"""The procedure with a fourth bead: the spread stent's PLM1..4 digitized and registered by the
simulated operator, the plan's fiducials localised in the CT and the stent reseated."""

from __future__ import annotations

import numpy as np

from navigation.procedure.config import ProcedureConfig
from navigation.sim.error_model import ErrorModel
from navigation.sim.operator import OperatorConfig, SimulatedOperator
from navigation.sim.procedure_truth import truth_report
from navigation.sim.world import SimWorld
from planning.case import Case
from planning.phantom import PhantomSpec, make_phantom


def test_plm4_is_digitized_and_registered(tmp_path):
    phantom = make_phantom(PhantomSpec(stent="spread", n_fiducials=4, voxel=1e-3))
    world = SimWorld.default(seed=3, phantom=phantom, errors=ErrorModel())
    plan = world.phantom.plan
    assert plan.fiducial_names == ("PLM1", "PLM2", "PLM3", "PLM4")
    case = Case.create(tmp_path / "case", plan=plan)
    assert case.procedure.n_fiducials == 4 and "digitize_plm4" in case.procedure.ids
    SimulatedOperator(case, world, OperatorConfig.quick(), ProcedureConfig.quick()).run()
    r = case.result("registration")
    assert set(r["fre_per_fiducial_mm"]) == {"PLM1", "PLM2", "PLM3", "PLM4"}
    assert all(0.0 < v < 1.5 for v in r["fre_per_fiducial_mm"].values())
    truth = truth_report(case, world)
    # each digitized bead against where it really sat at surgery (reseated), patient frame:
    # 0.7–1.7 mm, mostly shared by all four (the digitizer's tip calibration and the patient
    # marker's pose) — the FRE, 0.08–0.18 mm per bead, sees only what differs
    errs = [truth[f"digitize_plm{i}"]["error_mm"] for i in range(1, 5)]
    assert max(errs) < 2.5 and max(r["fre_per_fiducial_mm"].values()) < 0.5
    assert truth["registration"]["tre_entry_mm"] < 1.5
    # the case's registration used the CT-localised coordinates, not the TRUE beads
    pts = np.asarray([plan.fiducials[n] for n in plan.fiducial_names])
    np.testing.assert_allclose(case.plan.fiducial_points(), pts, atol=1e-9)  # saved in mm
    assert not np.allclose(pts, phantom.plan.fiducial_points(), atol=1e-7)
