"""The work of ``dentnav demo`` inside its (partial) report directory: phantom, case,
procedure, freehand and robot drilling, images, ``report.json``.

Everything is written below ``root`` (the command renames it into place at the end)::

    root/demo.json                       settings and the stages done (for --resume)
    root/phantom/ct/CT0001.dcm…          the synthetic CT (DICOM), plan.json, fiducials.json
    root/case/                           the patient case: every procedure step's result
    root/views_<moment>.png              the four views (top, front, lateral, 3D)
    root/dashboard_<moment>.png          views + CT slices + bullseye + depth gauge
    root/guidance/frame_000000.png…      the freehand guidance, frame by frame (+ guidance.avi)
    root/report.json                     every figure (mm, degrees)

Moments: ``after_registration`` (guidance ready, the handpiece above the entry, the
digitizer on the last fiducial), ``at_entry`` (the freehand drill starting to cut),
``at_depth`` (the deepest tracked frame).
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from dentnav.cli._demo_report import Settings, describe_step, procedure_figures
from planning import se3
from planning.atomic import PUBLIC, atomic_write_json
from planning.case import Case
from planning.errors import DentnavError
from planning.patient import PatientInfo
from planning.phantom import PhantomSpec, make_phantom, write_phantom
from planning.plan import CTReference

KIND = "dentnav.demo_report"
SCHEMA_VERSION = 1
MOMENTS = ("after_registration", "at_entry", "at_depth")


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _bar(desc: str, total: int) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, file=sys.stderr, leave=False, disable=None, unit="fr")


@contextlib.contextmanager
def _timed(timing: dict[str, float], name: str) -> Iterator[None]:
    t0 = time.perf_counter()
    try:
        yield
    finally:
        timing[name] = round(timing.get(name, 0.0) + time.perf_counter() - t0, 3)


class DemoSession:
    """One demo run in ``root`` (see the module docstring)."""

    def __init__(self, root: Path, settings: Settings) -> None:
        self.root, self.s = root, settings
        self.state_file = root / "demo.json"
        self.timing: dict[str, float] = {}
        self.report: dict[str, Any] = {}
        self.stages: list[str] = []
        if self.state_file.is_file():
            self.stages = list(json.loads(self.state_file.read_text())["stages"])

    def _stage(self, name: str) -> None:
        if name not in self.stages:
            self.stages.append(name)
        atomic_write_json(
            self.state_file, {"settings": self.s.to_dict(), "stages": self.stages}, PUBLIC
        )

    # --- the run ------------------------------------------------------------------------

    def run(self) -> dict[str, Any]:
        t0 = time.perf_counter()
        self._stage("started")
        with _timed(self.timing, "phantom_s"):
            phantom, volume = self._phantom()
        from navigation.sim.patient_motion import PatientMotion
        from navigation.sim.world import SimWorld

        world = SimWorld.default(self.s.seed, PatientMotion.typical(self.s.seed), phantom=phantom)
        case = self._case(phantom)
        with _timed(self.timing, "procedure_s"):
            outcome = self._procedure(case, world)
        from navigation.display.render import Dashboard, DashboardConfig

        views = Dashboard(DashboardConfig(layout="views", width_px=1200, height_px=1000))
        dash = Dashboard()
        images: dict[str, dict[str, str]] = {}
        with _timed(self.timing, "images_s"):
            state = self._ready_state(case, world, volume, outcome.t_end)
            images["after_registration"] = self._snapshot(views, dash, state, MOMENTS[0])
        if self.s.mode in ("freehand", "both"):
            with _timed(self.timing, "freehand_s"):
                sessions = self._freehand(case, world)
            with _timed(self.timing, "images_s"):
                images.update(self._freehand_images(views, dash, sessions[0], case, volume))
        else:
            self.report["freehand"] = {"available": False, "reason": "not requested (--mode)"}
        if self.s.mode in ("robot", "both"):
            with _timed(self.timing, "robot_s"):
                self._robot(case)
        else:
            self.report["robot"] = {"available": False, "reason": "not requested (--mode)"}
        self.report["images"] = images
        self.timing["total_s"] = round(time.perf_counter() - t0, 3)
        self.report = {
            "kind": KIND,
            "schema_version": SCHEMA_VERSION,
            "settings": {k: v for k, v in self.s.to_dict().items() if k not in ("out", "force")},
            **self.report,
            "timing_s": self.timing,
        }
        from dentnav.cli._io import jsonable

        atomic_write_json(self.root / "report.json", jsonable(self.report), PUBLIC)
        self._stage("report")
        return self.report

    # --- phantom and case -----------------------------------------------------------------

    def _phantom(self) -> tuple[Any, Any]:
        from planning.dicom import read_dicom_series

        spec = PhantomSpec(seed=self.s.seed)
        pdir = self.root / "phantom"
        if "phantom" not in self.stages:
            _say("dentnav demo: writing the synthetic jaw phantom (DICOM CT, plan) …")
            files = write_phantom(pdir, spec, force=True)
            self._stage("phantom")
        else:
            files = None
        phantom = make_phantom(spec)
        volume = read_dicom_series(pdir / "ct")  # the navigation shows the CT as read back
        plan = phantom.plan
        self.report["phantom"] = {
            "ct_dir": "phantom/ct",
            "slices": volume.dims[2],
            "series_uid": volume.series_uid,
            "voxel_mm": [round(float(v) * 1e3, 4) for v in volume.spacing],
            "plan": "phantom/plan.json",
            "implant": {k: v for k, v in plan.implant().to_dict().items() if k != "label"},
            "fiducials_mm": plan.to_dict()["fiducials_mm"],
            "written": files is not None,
        }
        return phantom, volume

    def _case(self, phantom: Any) -> Case:
        cdir = self.root / "case"
        if (cdir / "case.json").is_file():
            case = Case.open(cdir)
            _say(f"dentnav demo: resuming case {case.case_id} at "
                 f"{'the end' if case.next_step is None else case.next_step.id}")  # fmt: skip
            return case
        ct = CTReference(phantom.volume.series_uid, "../phantom/ct")
        patient = PatientInfo("PHANTOM-0001", notes="dentnav demo: synthetic jaw phantom")
        return Case.create(cdir, patient=patient, plan=phantom.plan, ct=ct)

    # --- procedure ------------------------------------------------------------------------

    def _procedure(self, case: Case, world: Any) -> Any:
        from navigation.procedure.config import ProcedureConfig
        from navigation.sim.operator import OperatorConfig, SimulatedOperator
        from navigation.sim.procedure_truth import truth_report

        seed, quick = self.s.seed, self.s.quick
        hands = OperatorConfig.quick(seed=seed) if quick else OperatorConfig(seed=seed)
        rules = ProcedureConfig.quick(seed=seed) if quick else ProcedureConfig(seed=seed)
        n = len(case.procedure.steps)
        _say(f"dentnav demo: the procedure in {n} steps (paper IV: the markers, the tip "
             "calibrations, the fiducials, the registration) by the simulated operator")  # fmt: skip
        outcome = SimulatedOperator(
            case, world, hands, rules, bar=_bar,
            on_step=lambda spec, r: _say(describe_step(spec, r)),
            on_skip=lambda spec, r: _say(describe_step(spec, r, done_before=True)),
        ).run()  # fmt: skip
        self.report["case"] = {"dir": "case", "case_id": case.case_id}
        self.report["procedure"] = procedure_figures(case, outcome)
        self.report["truth"] = truth_report(case, world)
        self._stage("procedure")
        return outcome

    def _ready_state(self, case: Case, world: Any, volume: Any, t: float) -> Any:
        """Guidance ready: the handpiece held 10 mm above the entry, the digitizer on the
        last fiducial, tracked and shown through the calibrated chain (eq. 1, eq. 2)."""
        from navigation.display.scene import DisplayState
        from navigation.guidance.guide import Guide
        from navigation.procedure.runner import chain_from_case

        chain = chain_from_case(case)
        imp = case.plan.implant()
        guide = Guide(chain, float(imp.drill_depth))
        tracker = world.tracker()
        p_dtip = np.asarray(case.result("calibrate_digitizer_tip")["tip_mm"]) * 1e-3
        last = case.plan.fiducial_names[-1]
        g = T_ct_dtip = None
        for k in range(24):
            tk = t + k / 48.0
            T_tool = world.T_cam_tool(world.T_cam_ct(tk) @ world.T_ct_tip_working(-0.010))
            T_dig = world.digitizer_pose_at(case.plan.fiducials[last], tk)
            res = tracker.process(world.render(tk, {"tool": T_tool, "digitizer": T_dig}))
            pat = res.markers[world.marker_name("patient")]
            tool = res.markers[world.marker_name("tool")]
            dig = res.markers[world.marker_name("digitizer")]
            g = guide.update(pat, tool, tk)
            if g.valid and dig.has_pose:
                T = dig.T_cam_marker.copy()
                T[:3, 3] = se3.apply(T, p_dtip)
                T_ct_dtip = chain.T_ct_patient @ se3.invert(pat.T_cam_marker) @ T
                break
        return DisplayState.from_guidance(
            case.plan, g, volume=volume, T_ct_dtip=T_ct_dtip, timestamp=tk,
            label=f"after registration: guidance ready (digitizer on {last})",
        )  # fmt: skip

    def _snapshot(self, views: Any, dash: Any, state: Any, moment: str) -> dict[str, str]:
        out = {}
        for name, board in (("views", views), ("dashboard", dash)):
            board.update(state)
            path = f"{name}_{moment}.png"
            board.save_png(self.root / path)
            out[name] = path
        return out

    # --- freehand ---------------------------------------------------------------------------

    def _freehand(self, case: Case, world: Any) -> list[Any]:
        from navigation.sim.freehand import FreehandConfig, run_session
        from navigation.sim.hand import HandConfig
        from navigation.sim.procedure_truth import freehand_calibration
        from planning.outcome import summarize

        cal = freehand_calibration(case, world)
        cfg = FreehandConfig(max_time=15.0 if self.s.quick else 40.0)
        sessions = []
        _say(f"dentnav demo: freehand drilling with the procedure's calibration "
             f"({self.s.trials} session{'s' if self.s.trials > 1 else ''}, simulated hand)")  # fmt: skip
        bar = _bar("freehand sessions", self.s.trials)
        try:
            for i in range(self.s.trials):
                seed = self.s.seed * 1000 + i
                hand = None
                if self.s.quick:  # a brisk surgeon: the same loop, shorter phases
                    rng = np.random.default_rng([seed, 0xF4EE])
                    hand = HandConfig.randomized(
                        rng, feed_rate=3e-3, slow_feed_rate=1.5e-3, approach_speed=0.06,
                        rest_time=0.1, settle_time=0.15, phase_timeout=2.0,
                    )  # fmt: skip
                r = run_session(world, cfg, hand=hand, seed=seed, calibration=cal)
                sessions.append(r)
                bar.update(1)
                d = r.deviation
                _say(
                    f"  freehand {i + 1}: "
                    + ("no hole drilled" if d is None else
                       f"entry {d.entry * 1e3:.2f} mm, apex {d.apex * 1e3:.2f} mm, "
                       f"angle {math.degrees(d.angle):.2f}°, depth {d.depth * 1e3:+.2f} mm")
                    + f" ({r.duration:.1f} s simulated, {r.frames} frames)"
                )  # fmt: skip
                case.add_record("drilling", {
                    "mode": "freehand", "trial": i, "seed": seed,
                    "deviation": None if d is None else d.to_dict(),
                })  # fmt: skip
        finally:
            bar.close()
        devs = [r.deviation for r in sessions if r.deviation is not None]
        first = sessions[0].to_dict()
        first.pop("calibration", None)
        self.report["freehand"] = {
            "available": True,
            "trials": len(sessions),
            "deviations": [
                None if r.deviation is None else r.deviation.to_dict() for r in sessions
            ],
            "summary": summarize(devs) if devs else None,
            "first_session": first,
            "calibration": cal.to_dict(),
        }
        self._stage("freehand")
        return sessions

    def _freehand_images(
        self, views: Any, dash: Any, session: Any, case: Case, volume: Any
    ) -> dict[str, Any]:
        from navigation.display.scene import DisplayState
        from navigation.display.writer import FrameWriter, render_session

        plan, trace = case.plan, session.trace

        def state(f: Any, what: str) -> DisplayState:
            return DisplayState.from_guidance(
                plan, f.guidance, volume=volume, timestamp=f.t, label=f"freehand: {what}",
                uncertainty=f.uncertainty,
            )  # fmt: skip

        images: dict[str, Any] = {}
        valid = [f for f in trace if f.guidance.valid]
        drill = [f for f in valid if f.phase == "drill"]
        if drill:  # the drill frame whose displayed depth is nearest the entry
            at_entry = min(drill, key=lambda f: abs(f.guidance.figures.depth))
            images["at_entry"] = self._snapshot(
                views, dash, state(at_entry, "at entry"), "at_entry"
            )
        # at depth: the hand stopped at the displayed depth (dwell), else the truly deepest
        dwell = [f for f in valid if f.phase == "dwell"]
        if dwell or valid:
            axis, entry = plan.implant().axis, plan.implant().entry
            deepest = dwell[0] if dwell else max(
                valid, key=lambda f: float((f.T_ct_tip_true[:3, 3] - entry) @ axis)
            )  # fmt: skip
            images["at_depth"] = self._snapshot(views, dash, state(deepest, "at depth"), "at_depth")
        n = min(self.s.frames, len(trace))
        picks = np.unique(np.linspace(0, len(trace) - 1, n).round().astype(int))
        states = (state(trace[i], trace[i].phase) for i in picks)
        fps = max(1.0, len(picks) / max(session.duration, 1e-3) * 4.0)
        rendered = render_session(
            dash, states, FrameWriter(self.root / "guidance", fps=min(fps, 30.0))
        )
        images["guidance"] = {
            "dir": "guidance",
            "frames": rendered.written.frames,
            "video": None if rendered.written.video is None else "guidance/guidance.avi",
            "render_ms_per_frame": round(rendered.render_s * 1e3, 1),
            "speedup": 4.0,
        }
        return images

    # --- robot ------------------------------------------------------------------------------

    def _robot(self, case: Case) -> None:
        """Robot-held drilling: ``robot.sim.campaign.run_campaign`` (each trial calibrates
        itself: hand-eye, the drill on its divot, a robot-held registration), or reported as
        not available when the robot package cannot be imported (no pin or pybullet)."""
        try:
            from robot.sim.campaign import run_campaign
        except ImportError as exc:
            _say(f"dentnav demo: robot: not available (robot.sim.campaign: {exc})")
            self.report["robot"] = {"available": False, "reason": f"robot.sim.campaign: {exc}"}
            return
        n = self.s.trials
        _say(f"dentnav demo: robot-held drilling (robot.sim.campaign, {n} trial{'s' * (n > 1)})")
        bar = _bar("robot trials", n)
        try:
            result = run_campaign(n, self.s.seed, progress=lambda *_: bar.update(1))
        except DentnavError as exc:
            _say(f"dentnav demo: robot: failed ({exc})")
            self.report["robot"] = {"available": True, "error": str(exc)}
            return
        finally:
            bar.close()
        self.report["robot"] = {
            "available": True, "source": "robot.sim.campaign", "summary": _plain(result)
        }  # fmt: skip
        summary = {k: v for k, v in (self.report["robot"]["summary"] or {}).items()
                   if k != "per_trial"}  # fmt: skip
        case.add_record("drilling", {"mode": "robot", "summary": summary})
        self._stage("robot")


def _plain(obj: Any) -> Any:
    from dentnav.cli._io import jsonable

    return jsonable(obj)


__all__ = ["MOMENTS", "DemoSession"]
