"""The simulated operator performs the procedure of a case on the simulated camera, feeding
its events and tracking results to the procedure session from outside."""

from __future__ import annotations

import math

import numpy as np
import pytest

from navigation.procedure import events as ev
from navigation.procedure.config import ProcedureConfig
from navigation.procedure.runner import chain_from_case
from navigation.sim.motions import PivotMotion, Tremor, emission_angles, facing_pose
from navigation.sim.operator import OperatorConfig, SimulatedOperator
from navigation.sim.patient_motion import PatientMotion
from navigation.sim.procedure_truth import freehand_calibration, truth_report
from navigation.sim.world import SimWorld
from planning import se3
from planning.case import Case
from planning.errors import (
    CalibrationError,
    CaseError,
    DigitizationError,
    InputError,
    TrackingError,
)

SEED = 3


def _world() -> SimWorld:
    return SimWorld.default(seed=SEED, motion=PatientMotion.typical(SEED))


def _operator(case: Case, world: SimWorld, rules: ProcedureConfig | None = None, **kw):
    """The quick operator and procedure of the tests."""
    hands = kw.pop("hands", OperatorConfig.quick())
    return SimulatedOperator(case, world, hands, rules or ProcedureConfig.quick(), **kw)


class _Interrupt:
    """A progress-bar factory that raises KeyboardInterrupt (Ctrl-C) in the middle of the
    step whose bar description contains ``where``."""

    def __init__(self, where: str, after: int) -> None:
        self.where, self.after = where, after

    def __call__(self, desc: str, total: int) -> _Interrupt:
        self.active, self.count = self.where in desc, 0
        return self

    def update(self, n: int = 1) -> None:
        self.count += n
        if self.active and self.count >= self.after:
            raise KeyboardInterrupt

    def close(self) -> None:
        pass


@pytest.fixture(scope="module")
def interrupted_then_resumed(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Run until Ctrl-C in the middle of PLM1, reopen the case, resume to the end."""
    d = tmp_path_factory.mktemp("proc") / "case"
    world = _world()
    case = Case.create(d, plan=world.phantom.plan)
    with pytest.raises(KeyboardInterrupt):
        _operator(case, world, bar=_Interrupt("PLM1", 10)).run()
    reopened = Case.open(d)
    before = {e.step: (e.seq, e.result) for e in reopened.entries}
    next_after_interrupt = reopened.next_step.id
    seen: list[str] = []
    skipped: list[str] = []
    out = _operator(
        reopened, _world(), on_step=lambda s, r: seen.append(s.id),
        on_skip=lambda s, r: skipped.append(s.id),
    ).run()  # fmt: skip
    return {
        "dir": d,
        "before": before,
        "next": next_after_interrupt,
        "out": out,
        "seen": seen,
        "reported_skipped": skipped,
        "case": Case.open(d),
        "world": _world(),
    }


def test_interrupt_leaves_a_resumable_case(interrupted_then_resumed: dict) -> None:
    r = interrupted_then_resumed
    assert r["next"] == "digitize_plm1"
    assert set(r["before"]) == {
        "install_patient_marker", "patient_information", "recognise_patient_marker",
        "recognise_digitizer_marker", "recognise_handpiece_marker",
        "calibrate_digitizer_tip", "calibrate_handpiece_tip",
    }  # fmt: skip
    out = r["out"]
    assert out.skipped == tuple(r["before"])
    assert out.ran == ("digitize_plm1", "digitize_plm2", "digitize_plm3", "registration")
    assert list(out.ran) == r["seen"]
    assert r["reported_skipped"] == list(r["before"])  # reported in procedure order
    assert out.complete and out.chain is not None
    # completed steps were not recomputed: one journal entry each, unchanged
    case = r["case"]
    steps = [e.step for e in case.entries]
    for step, (seq, result) in r["before"].items():
        assert steps.count(step) == 1
        entry = next(e for e in case.entries if e.step == step)
        assert entry.seq == seq and entry.result == result
    # the resumed run continued the simulated clock
    t7 = case.result("calibrate_handpiece_tip")["t_end_s"]
    assert case.result("digitize_plm1")["t_end_s"] > t7


def test_markers_recognised(interrupted_then_resumed: dict) -> None:
    case, world = interrupted_then_resumed["case"], interrupted_then_resumed["world"]
    k = ProcedureConfig.quick().recognise_consecutive
    for step, role in (
        ("recognise_patient_marker", "patient"),
        ("recognise_digitizer_marker", "digitizer"),
        ("recognise_handpiece_marker", "tool"),
    ):
        r = case.result(step)
        assert r["marker"] == world.marker_name(role)
        assert r["consecutive_ok"] == k and r["frames"] >= k
        assert r["first_ok_frame"] > 0  # not seen while turned away / covered
        assert sorted(r["leds_used"]) == list(range(world.markers[role].n_leds))
        assert 0.0 < r["rms_mm"] < 1.0
        assert 450 < r["distance_mm"] < 650
    assert case.result("install_patient_marker")["marker"] == "L"


def test_tip_calibrations_match_the_truth(interrupted_then_resumed: dict) -> None:
    case, world = interrupted_then_resumed["case"], interrupted_then_resumed["world"]
    truth = truth_report(case, world)
    for step in ("calibrate_digitizer_tip", "calibrate_handpiece_tip"):
        r = case.result(step)
        assert truth[step]["tip_error_mm"] < 0.5
        assert r["verdict"] in ("good", "marginal")
        assert r["spread_deg"] >= 30.0
        assert 0.0 < r["rms_mm"] < 2.0
        assert r["n_inliers"] >= 0.8 * r["n_poses"]
        assert r["attempts"][-1]["outcome"] == r["verdict"]
    assert truth["calibrate_handpiece_tip"]["axis_error_deg"] < 1.5
    T = np.asarray(case.result("calibrate_handpiece_tip")["T_marker_tip_mm"])
    se3.validate_transform(se3.from_mm(T))


def test_registration_plausible_and_close_to_truth(interrupted_then_resumed: dict) -> None:
    case, world = interrupted_then_resumed["case"], interrupted_then_resumed["world"]
    r = case.result("registration")
    truth = truth_report(case, world)["registration"]
    assert 0.0 < r["fre_mm"] < 1.0
    assert set(r["fre_per_fiducial_mm"]) == {"PLM1", "PLM2", "PLM3"}
    assert 0.0 < r["tre_entry_mm"] < 2.0 and 0.0 < r["tre_apex_mm"] < 2.0
    assert truth["tre_entry_mm"] < 1.5 and truth["tre_apex_mm"] < 2.0
    assert truth["rotation_error_deg"] < 5.0  # 3 beads in a 12 mm × 44 mm triangle
    for i in (1, 2, 3):
        assert (
            case.result(f"digitize_plm{i}")["n_frames"] == ProcedureConfig.quick().digitize_window
        )
    # the chain of eq. 1 puts the true tip near the planned entry when it is there
    chain = chain_from_case(case)
    T_ct_tip = world.T_ct_tip_working()
    T_cam_tip = world.T_cam_ct(0.0) @ T_ct_tip
    T_path_tip = chain.T_path_tip(world.T_cam_patient(0.0), world.T_cam_tool(T_cam_tip))
    assert np.linalg.norm(T_path_tip[:3, 3]) < 2.0e-3
    cal = freehand_calibration(case, world)
    assert cal.registration.fre * 1e3 == pytest.approx(r["fre_mm"], abs=1e-9)
    assert cal.tool_pivot.rms * 1e3 == pytest.approx(
        case.result("calibrate_handpiece_tip")["rms_mm"]
    )


def test_poor_pivot_is_refused_and_retried(tmp_path) -> None:
    world = _world()
    case = Case.create(tmp_path / "c", plan=world.phantom.plan)
    hands = OperatorConfig.quick(pivot_spreads=(math.radians(8.0), math.radians(32.0)))
    out = _operator(case, world, hands=hands).run(stop_after="calibrate_digitizer_tip")
    assert out.ran[-1] == "calibrate_digitizer_tip" and not out.complete and out.chain is None
    r = case.result("calibrate_digitizer_tip")
    first, second = r["attempts"]
    assert first["outcome"] == "refused" and "rotation spread" in first["reason"]
    assert second["outcome"] in ("good", "marginal")
    assert truth_report(case, world)["calibrate_digitizer_tip"]["tip_error_mm"] < 0.5
    assert case.next_step.id == "calibrate_handpiece_tip"
    # an operator out of (wider) motions gives up, naming the instrument; nothing is saved
    narrow = OperatorConfig.quick(pivot_spreads=(math.radians(8.0),))
    with pytest.raises(CalibrationError, match="T tip calibration: got 1 attempts refused"):
        _operator(case, world, hands=narrow).run()
    assert case.next_step.id == "calibrate_handpiece_tip"


def test_marker_not_recognised_raises(tmp_path) -> None:
    world = _world()
    case = Case.create(tmp_path / "c", plan=world.phantom.plan)
    rules = ProcedureConfig.quick(recognise_max_frames=6)  # the hand still covers the marker
    with pytest.raises(TrackingError, match=r"marker 'L' \(patient\) recognition"):
        _operator(case, world, rules).run()
    assert case.next_step.id == "recognise_patient_marker"  # steps 1–2 kept


def test_digitization_without_still_window_refused(interrupted_then_resumed: dict) -> None:
    case, world = interrupted_then_resumed["case"], interrupted_then_resumed["world"]
    n = len(case.entries)
    operator = _operator(case, world, ProcedureConfig.quick(digitize_max_frames=3))
    with pytest.raises(DigitizationError, match="PLM2: got no still window"):
        operator.perform(case.procedure.spec("digitize_plm2"))
    assert len(case.entries) == n and case.next_step is None  # nothing written


def test_bad_arguments(tmp_path) -> None:
    world = _world()
    with pytest.raises(CaseError, match="case plan"):
        SimulatedOperator(Case.create(tmp_path / "a"), world)
    case = Case.create(tmp_path / "b", plan=world.phantom.plan)
    with pytest.raises(InputError, match="step: got plm9, expected one of install_patient_marker"):
        SimulatedOperator(case, world).run(stop_after="plm9")
    with pytest.raises(CaseError, match="completed procedure"):
        freehand_calibration(case, world)
    idle = SimulatedOperator(case, world)
    idle.hands.recognise = lambda *args: ev.Progress(waiting="frames of marker L")
    with pytest.raises(
        InputError, match=r"step 3 recognise_patient_marker: got frames of marker L"
    ):
        idle.perform(case.procedure.spec("recognise_patient_marker"))
    with pytest.raises(InputError, match=r"PivotMotion\.spread"):
        PivotMotion(spread=math.radians(70.0))
    with pytest.raises(InputError, match=r"OperatorConfig\.pivot_spreads"):
        OperatorConfig(pivot_spreads=())
    with pytest.raises(InputError, match=r"OperatorConfig\.fps: got 5, expected 10–500 Hz"):
        OperatorConfig(fps=5.0)
    with pytest.raises(InputError, match=r"OperatorConfig\.digitize_settle: got -1"):
        OperatorConfig.quick(digitize_settle=-1.0)


def test_facing_pose_and_motions_stay_in_the_led_cone() -> None:
    world = _world()
    m = world.markers["tool"]
    b = world.T_tool_tip[:3, 3]
    tip = np.array([0.07, 0.03, 0.55])
    eye = np.array([0.06, 0.0, 0.0])
    T = facing_pose(tip, b, (0.0, 0.7, 0.7), m.normal, eye)
    assert np.allclose(se3.apply(T, b), tip, atol=1e-12)
    n_cam = T[:3, :3] @ m.normal
    centre = T[:3, 3]
    assert math.degrees(se3.angle_between(n_cam, eye - centre)) < 0.01
    motion = PivotMotion(spread=math.radians(32.0), tremor=Tremor(amplitude=0.0, drift=0.0))
    worst = 0.0
    for t in np.linspace(0.0, motion.duration, 50):
        P = motion.pose(T, b, t)
        assert np.allclose(se3.apply(P, b), tip, atol=1e-9)  # the tip stays in the divot
        worst = max(
            worst, float(emission_angles(P, m, [np.zeros(3), world.rig.right_center]).max())
        )
    half = world.camera.config.emission_half_angle_deg
    assert 25.0 < math.degrees(worst) < half
