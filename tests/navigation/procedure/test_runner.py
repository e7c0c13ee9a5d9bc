"""The paper's procedure (IV, steps 1–10) on the simulated camera, driven from the case."""

from __future__ import annotations

import math

import numpy as np
import pytest

from navigation.procedure.calibration import (
    fit_spin_axis,
    pivot_from_dict,
    pivot_result_dict,
    pivot_with_retries,
)
from navigation.procedure.runner import ProcedureRunner, RunnerConfig, chain_from_case
from navigation.sim.motions import PivotMotion, Tremor, emission_angles, facing_pose
from navigation.sim.patient_motion import PatientMotion
from navigation.sim.pivot import PivotSimulation
from navigation.sim.procedure_truth import freehand_calibration, truth_report
from navigation.sim.world import SimWorld
from planning import se3
from planning.case import Case
from planning.errors import (
    CalibrationError,
    CaseError,
    DigitizationError,
    GeometryError,
    InputError,
    TrackingError,
)

SEED = 3


def _world() -> SimWorld:
    return SimWorld.default(seed=SEED, motion=PatientMotion.typical(SEED))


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
    runner = ProcedureRunner(case, world, RunnerConfig.quick(), bar=_Interrupt("PLM1", 10))
    with pytest.raises(KeyboardInterrupt):
        runner.run()
    reopened = Case.open(d)
    before = {e.step: (e.seq, e.result) for e in reopened.entries}
    next_after_interrupt = reopened.next_step.id
    seen: list[str] = []
    out = ProcedureRunner(
        reopened, _world(), RunnerConfig.quick(), on_step=lambda s, r: seen.append(s.id)
    ).run()
    return {
        "dir": d,
        "before": before,
        "next": next_after_interrupt,
        "out": out,
        "seen": seen,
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
    k = RunnerConfig.quick().recognise_consecutive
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
        assert case.result(f"digitize_plm{i}")["n_frames"] == RunnerConfig.quick().digitize_window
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
    cfg = RunnerConfig.quick(pivot_spreads=(math.radians(8.0), math.radians(32.0)))
    out = ProcedureRunner(case, world, cfg).run(stop_after="calibrate_digitizer_tip")
    assert out.ran[-1] == "calibrate_digitizer_tip" and not out.complete and out.chain is None
    r = case.result("calibrate_digitizer_tip")
    first, second = r["attempts"]
    assert first["outcome"] == "refused" and "rotation spread" in first["reason"]
    assert second["outcome"] in ("good", "marginal")
    assert truth_report(case, world)["calibrate_digitizer_tip"]["tip_error_mm"] < 0.5
    assert case.next_step.id == "calibrate_handpiece_tip"


def test_marker_not_recognised_raises(tmp_path) -> None:
    world = _world()
    case = Case.create(tmp_path / "c", plan=world.phantom.plan)
    cfg = RunnerConfig.quick(recognise_max_frames=6)  # the hand still covers the marker
    with pytest.raises(TrackingError, match=r"marker 'L' \(patient\) recognition"):
        ProcedureRunner(case, world, cfg).run()
    assert case.next_step.id == "recognise_patient_marker"  # steps 1–2 kept


def test_digitization_without_still_window_refused(interrupted_then_resumed: dict) -> None:
    case, world = interrupted_then_resumed["case"], interrupted_then_resumed["world"]
    n = len(case.entries)
    runner = ProcedureRunner(case, world, RunnerConfig.quick(digitize_max_frames=3))
    with pytest.raises(DigitizationError, match="PLM2: got no still window"):
        runner.run_step(case.procedure.spec("digitize_plm2"))
    assert len(case.entries) == n and case.next_step is None  # nothing written


def test_bad_arguments(tmp_path) -> None:
    world = _world()
    with pytest.raises(CaseError, match="case plan"):
        ProcedureRunner(Case.create(tmp_path / "a"), world)
    case = Case.create(tmp_path / "b", plan=world.phantom.plan)
    with pytest.raises(InputError, match="step: got plm9, expected one of install_patient_marker"):
        ProcedureRunner(case, world).run(stop_after="plm9")
    with pytest.raises(CaseError, match="completed procedure"):
        freehand_calibration(case, world)
    with pytest.raises(InputError, match=r"PivotMotion\.spread"):
        PivotMotion(spread=math.radians(70.0))
    with pytest.raises(InputError, match=r"RunnerConfig\.pivot_method: got magic"):
        RunnerConfig(pivot_method="magic")
    with pytest.raises(InputError, match=r"RunnerConfig\.digitize_window: got 1, expected ≥ 2"):
        RunnerConfig.quick(digitize_window=1)
    with pytest.raises(InputError, match=r"RunnerConfig\.pivot_spreads"):
        RunnerConfig(pivot_spreads=())


# --- calibration policy and geometry (no rendering) ---------------------------------------


def test_pivot_retry_policy_with_a_slipping_tip() -> None:
    """A tip that leaves the divot: the robust solver rejects those poses; the algebraic
    one is dragged off (or refused as poor)."""
    sim = PivotSimulation(max_tilt=math.radians(30.0))
    b = sim.tip_offset
    T0 = se3.make_transform(
        np.diag([1.0, -1.0, -1.0]), sim.pivot_point - np.diag([1.0, -1.0, -1.0]) @ b
    )
    rng = np.random.default_rng(0)
    calls: list[float] = []

    def track(motion: PivotMotion):
        calls.append(motion.spread)
        poses = np.stack([motion.pose(T0, b, t) for t in np.linspace(0, motion.duration, 120)])
        noise = rng.normal(scale=0.05e-3, size=(len(poses), 3))
        poses[:, :3, 3] += noise
        return poses

    slip = PivotMotion(spread=math.radians(32.0), slip=4e-3)
    r, attempts = pivot_with_retries(track, [slip], "T", "robust", seed=1)
    assert np.linalg.norm(r.tip_offset - b) < 0.3e-3
    assert r.n_inliers < r.n_poses  # the slipped poses are out
    assert attempts[0].outcome in ("good", "marginal")
    alg, _ = pivot_with_retries(track, [slip], "T", "algebraic")
    assert np.linalg.norm(alg.tip_offset - b) > np.linalg.norm(r.tip_offset - b)
    # too little spread every time: refused, named
    with pytest.raises(CalibrationError, match="T tip calibration: got 2 attempts refused"):
        pivot_with_retries(track, [PivotMotion(spread=math.radians(5.0))] * 2, "T")
    # the stored result reads back
    d = pivot_result_dict(r, attempts)
    back = pivot_from_dict(d)
    assert np.allclose(back.tip_offset, r.tip_offset) and back.verdict is r.verdict
    assert back.n_inliers == r.n_inliers


def test_fit_spin_axis_known_axis() -> None:
    rng = np.random.default_rng(4)
    u_m = np.array([0.2, -0.6, 0.77])
    u_m /= np.linalg.norm(u_m)
    tip = 0.08 * u_m + np.array([0.0, 0.03, 0.0])
    R0 = se3.random_transform(rng)[:3, :3]
    poses = []
    for th in np.linspace(-0.7, 0.7, 40):
        R = (
            R0
            @ se3.from_rotvec(u_m * th)[:3, :3]
            @ se3.from_rotvec(rng.normal(size=3) * 1e-3)[:3, :3]
        )
        poses.append(se3.make_transform(R, rng.normal(size=3) * 0.01))
    fit = fit_spin_axis(np.stack(poses), tip)
    assert math.degrees(se3.angle_between(fit.axis, u_m)) < 0.2
    assert fit.range == pytest.approx(1.4, abs=0.01)
    flipped = fit_spin_axis(np.stack(poses), -tip)  # the sign follows the tip side
    assert np.dot(flipped.axis, u_m) < 0
    with pytest.raises(GeometryError, match="sleeve spin range: got"):
        fit_spin_axis(np.stack(poses[18:22] * 2), tip)
    with pytest.raises(GeometryError, match="sleeve spin poses: got 3 poses"):
        fit_spin_axis(np.stack(poses[:3]), tip)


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
