"""The paper's intraoperative procedure (IV, steps 1–10) driven from the case, on the
simulated camera: every step renders images of the :class:`~navigation.sim.world.SimWorld`,
runs the :class:`~navigation.tracking.tracker.Tracker` on them and saves its result to the
:class:`~planning.case.Case` (atomically) as soon as it is complete.

=====  ============================  =========================================================
step   what the runner does          result (mm, degrees — file units)
=====  ============================  =========================================================
1      install the patient marker    ``marker``, ``mount``, ``n_leds``
2      patient information           :class:`~planning.patient.PatientInfo`
3–5    recognise patient / digitizer marker brought into view; ok in ``k`` consecutive frames:
       / handpiece marker            ``marker``, ``frames``, ``rms_mm``, ``leds_used`` …
6–7    tip calibration by pivoting   pivot about a divot (≥ 30° spread, inside the LED cone),
       (eq. 3)                       :func:`navigation.calibration.pivot.calibrate_pivot` on the tracked
                                     poses; a refused or *poor* calibration is retried with a
                                     wider motion: ``tip_mm``, ``rms_mm``, ``spread_deg``,
                                     ``verdict``, ``attempts``; the handpiece also spins in a
                                     sleeve for its drill axis: ``axis``, ``T_marker_tip_mm``
8–10   digitize PLM1..n (eq. 2)      tip held on the stent bead with tremor,
                                     :class:`navigation.calibration.digitize.Digitizer` over a still
                                     window: ``point_mm`` (patient-marker frame), jitter
11     registration                  :meth:`navigation.calibration.registration.Registration.fit`; FRE
                                     over ``max_fre`` re-digitizes the worst fiducial once:
                                     ``T_ct_patient_mm``, ``fre_mm``, ``tre_entry_mm`` …
=====  ============================  =========================================================

Then guidance is ready: :func:`chain_from_case` builds paper eq. 1 from the case.

Resumable: :meth:`ProcedureRunner.run` starts at ``case.next_step``; steps already done are
not recomputed (their results are read from the case).  Each result stores ``t_end_s``,
the simulated time at which it finished, so a resumed run continues the patient's motion
from there.  Simulated operator motions: :mod:`navigation.sim.motions`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

import numpy as np

from navigation.calibration.digitize import Digitizer
from navigation.calibration.registration import Registration
from navigation.guidance.chain import TransformChain
from navigation.markers.pose import MarkerPose, MarkerStatus
from navigation.procedure.calibration import fit_spin_axis, pivot_result_dict, pivot_with_retries
from navigation.procedure.config import RunnerConfig
from navigation.sim.motions import (
    BringIn,
    PivotMotion,
    SleeveSpin,
    Tremor,
    about_tip,
    best_hold,
    divot_candidates,
)
from navigation.tracking.tracker import TrackingResult
from planning import se3
from planning.case import Case
from planning.errors import (
    CaseError,
    DigitizationError,
    RegistrationError,
    TrackingError,
)
from planning.patient import PatientInfo
from planning.procedure import StepSpec
from planning.se3 import Array

MM = 1e-3
ROLES = ("patient", "digitizer", "tool")
_RECOGNISE = {
    "recognise_patient_marker": "patient",
    "recognise_digitizer_marker": "digitizer",
    "recognise_handpiece_marker": "tool",
}
_CALIBRATE = {"calibrate_digitizer_tip": "digitizer", "calibrate_handpiece_tip": "tool"}


class Bar(Protocol):
    """What the runner needs of a progress bar (``tqdm`` fits)."""

    def update(self, n: int = 1) -> object: ...
    def close(self) -> None: ...


class _NoBar:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


class ProcedureOutcome(NamedTuple):
    """What :meth:`ProcedureRunner.run` did: the steps it ran (in order), the ones it found
    done, every step result (from the case), whether the procedure is complete, the chain of
    eq. 1 (``None`` until complete) and the simulated time at the end [s]."""

    ran: tuple[str, ...]
    skipped: tuple[str, ...]
    results: dict[str, dict[str, Any]]
    complete: bool
    chain: TransformChain | None
    t_end: float


def T_tool_tip_from_case(case: Case) -> Array:
    """The handpiece tip frame in its marker frame [m] (z along the drill) from step 7."""
    r = case.result("calibrate_handpiece_tip")
    if "T_marker_tip_mm" in r:
        return se3.from_mm(np.asarray(r["T_marker_tip_mm"], dtype=float))
    return se3.make_transform(None, np.asarray(r["tip_mm"], dtype=float) * MM)


def chain_from_case(case: Case, site: int | None = None) -> TransformChain:
    """Paper eq. 1 from a completed case: plan path, registration and handpiece tip."""
    if case.plan is None:
        raise CaseError(field="case plan", value="none", expected="a case with a plan")
    return TransformChain(
        case.plan.T_ct_path(site), case.T_ct_patient(), T_tool_tip_from_case(case)
    )


def _mm(v: Array) -> list[float]:
    return [round(float(x) * 1e3, 6) for x in np.ravel(v)]


class ProcedureRunner:
    """Runs the procedure of a :class:`Case` with a simulated world (see module docstring).

    Parameters
    ----------
    case: the patient case (with its plan); results are written to it.
    world: a :class:`navigation.sim.world.SimWorld` (rig, camera, markers, phantom, truth).
    config: :class:`RunnerConfig`.
    patient: patient information for step 2 (default: an anonymous phantom record).
    bar: ``bar(description, total) -> Bar``, a progress bar per step (e.g. ``tqdm``).
    on_step: called with ``(spec, result)`` after each step is saved.
    """

    def __init__(
        self,
        case: Case,
        world: Any,
        config: RunnerConfig | None = None,
        *,
        patient: PatientInfo | None = None,
        bar: Callable[[str, int], Bar] | None = None,
        on_step: Callable[[StepSpec, dict[str, Any]], None] | None = None,
    ) -> None:
        if case.plan is None:
            raise CaseError(field="case plan", value="none", expected="a case with a plan")
        self.case, self.world = case, world
        self.cfg = config or RunnerConfig()
        self.patient = patient or PatientInfo(
            "PHANTOM-0001", notes="synthetic jaw phantom (dentnav simulation)"
        )
        self._bar = bar or (lambda desc, total: _NoBar())
        self.on_step = on_step
        self.names = {role: world.markers[role].name for role in ROLES}
        self.tracker = world.tracker()
        implant = case.plan.implant()
        T_cam_path = world.T_cam_ct(0.0) @ implant.T_ct_path
        self.axis_cam = T_cam_path[:3, 2]  # planned drilling direction at rest
        self.entry_cam = T_cam_path[:3, 3]
        done = [r.get("t_end_s", 0.0) for r in case.state.results.values()]
        self.t = float(max(done, default=0.0))
        self.frames = 0  #: frames rendered by this runner
        self.b_tip = {"tool": world.T_tool_tip[:3, 3], "digitizer": world.T_digitizer_dtip[:3, 3]}

    # --- driving ------------------------------------------------------------------------

    def run(self, stop_after: str | None = None) -> ProcedureOutcome:
        """Run from ``case.next_step`` to the end (or through ``stop_after``)."""
        if stop_after is not None:
            self.case.procedure.spec(stop_after)  # validates the id
        skipped = tuple(s.id for s in self.case.procedure.steps if self._done(s.id))
        ran: list[str] = []
        while (spec := self.case.next_step) is not None:
            result = self.run_step(spec)
            ran.append(spec.id)
            if self.on_step is not None:
                self.on_step(spec, result)
            if spec.id == stop_after:
                break
        complete = self.case.next_step is None
        results = {s: dict(r) for s, r in self.case.state.results.items()}
        chain = chain_from_case(self.case) if complete else None
        return ProcedureOutcome(tuple(ran), skipped, results, complete, chain, self.t)

    def _done(self, step: str) -> bool:
        return self.case.state.state[step].value == "done"

    def run_step(self, spec: StepSpec) -> dict[str, Any]:
        """Run one step and save its result to the case; returns the saved result."""
        sid, f0, w0 = spec.id, self.frames, time.perf_counter()
        if sid == "install_patient_marker":
            m = self.world.markers["patient"]
            result = {"marker": m.name, "mount": "stent clamp", "n_leds": m.n_leds}
        elif sid == "patient_information":
            self.case.set_patient(self.patient)
            return self.case.result(sid)
        elif sid in _RECOGNISE:
            result = self._recognise(spec, _RECOGNISE[sid])
        elif sid in _CALIBRATE:
            result = self._calibrate(spec, _CALIBRATE[sid])
        elif sid.startswith("digitize_plm"):
            result = self._digitize(spec, int(sid.removeprefix("digitize_plm")))
        else:  # registration
            result = self._register(spec)
        result["t_end_s"] = round(self.t, 6)
        result["frames_rendered"] = self.frames - f0
        result["wall_s"] = round(time.perf_counter() - w0, 3)
        self.case.complete(sid, result)
        return self.case.result(sid)

    # --- frames -------------------------------------------------------------------------

    def _frame(
        self, poses: dict[str, Array], occluded: dict[str, list[int]] | None = None
    ) -> TrackingResult:
        """Render the patient marker (always on the jaw) and ``poses`` at the current time,
        track, and advance the clock by one frame."""
        scene = {"patient": self.world.T_cam_patient(self.t), **poses}
        frame = self.world.render(self.t, scene, stray=self.cfg.stray, occluded=occluded)
        self.t += 1.0 / self.cfg.fps
        self.frames += 1
        return self.tracker.process(frame)

    def _place(
        self, role: str, tips_cam: Array, motion: Callable[[Array], list[Array]] | None = None
    ) -> Array:
        """How the operator holds ``role`` (:func:`navigation.sim.motions.best_hold`): tip at
        one of ``tips_cam``, marker facing the cameras, clear of the patient marker."""
        others = se3.apply(self.world.T_cam_patient(self.t), self.world.markers["patient"].leds)
        return best_hold(
            self.world.rig, self.world.markers[role], self.b_tip[role], tips_cam,
            self.axis_cam, others, motion,
        )  # fmt: skip

    def _tremor(self, number: int, **kw: float) -> Tremor:
        base = self.cfg.tremor
        params = dict(amplitude=base.amplitude, angle=base.angle, drift=base.drift)
        return Tremor(**{**params, **kw}, seed=self.cfg.seed * 1000 + number)

    def _marker(self, res: TrackingResult, role: str) -> MarkerPose:
        return res.markers[self.names[role]]

    # --- steps 3–5 ----------------------------------------------------------------------

    def _recognise(self, spec: StepSpec, role: str) -> dict[str, Any]:
        cfg, name = self.cfg, self.names[role]
        if role == "patient":  # the assistant's hand leaves the stent marker
            pose = None
            t_clear = self.t + 0.25
        else:
            T_work = self._place(role, (self.entry_cam - 0.02 * self.axis_cam)[None])
            motion = BringIn(duration=0.5, tremor=self._tremor(spec.number))
            pose, t0 = T_work, self.t
        bar = self._bar(f"{spec.number} recognise {name}", cfg.recognise_max_frames)
        run: list[MarkerPose] = []
        counts: dict[str, int] = {}
        first_seen = None
        try:
            for k in range(cfg.recognise_max_frames):
                if pose is None:
                    occ = {"patient": [0, 1]} if self.t < t_clear else None
                    res = self._frame({}, occ)
                else:
                    res = self._frame({role: motion.pose(pose, self.b_tip[role], self.t - t0)})
                mp = self._marker(res, role)
                counts[mp.status.value] = counts.get(mp.status.value, 0) + 1
                bar.update(1)
                if mp.status is MarkerStatus.OK:
                    first_seen = k if first_seen is None else first_seen
                    run.append(mp)
                    if len(run) == cfg.recognise_consecutive:
                        break
                else:
                    run.clear()
            else:
                raise TrackingError(
                    field=f"marker '{name}' ({role}) recognition",
                    value=f"not ok in {cfg.recognise_consecutive} consecutive frames "
                    f"within {cfg.recognise_max_frames} frames ({counts})",
                    expected="the marker in view, facing the camera",
                )
        finally:
            bar.close()
        rms = np.array([p.rms for p in run])
        pos = np.mean([p.T_cam_marker[:3, 3] for p in run], axis=0)
        return {
            "marker": name,
            "role": role,
            "frames": k + 1,
            "first_ok_frame": first_seen,
            "consecutive_ok": len(run),
            "rms_mm": float(rms.mean() * 1e3),
            "rms_max_mm": float(rms.max() * 1e3),
            "leds_used": [int(i) for i in run[-1].leds_used],
            "n_leds": self.world.markers[role].n_leds,
            "statuses": counts,
            "position_mm": _mm(pos),
            "distance_mm": float(np.linalg.norm(pos) * 1e3),
        }

    # --- steps 6–7 ----------------------------------------------------------------------

    def _tracked(
        self, role: str, poses_fn: Callable[[float], Array], n: int, bar: Bar
    ) -> tuple[Array, dict[str, int]]:
        """Render ``n`` frames of ``poses_fn(t since start)``: the ok tracked poses (K, 4, 4)
        and the count of each marker status."""
        t0, out, counts = self.t, [], {}
        for _ in range(n):
            mp = self._marker(self._frame({role: poses_fn(self.t - t0)}), role)
            counts[mp.status.value] = counts.get(mp.status.value, 0) + 1
            if mp.status is MarkerStatus.OK:
                out.append(mp.T_cam_marker)
            bar.update(1)
        return (np.stack(out) if out else np.zeros((0, 4, 4))), counts

    def _motions(self, number: int) -> list[PivotMotion]:
        cfg = self.cfg
        return [
            PivotMotion(
                cfg.pivot_duration,
                spread,
                slip=cfg.pivot_slip if a == 0 else 0.0,
                tremor=self._tremor(number * 10 + a, amplitude=0.03e-3, drift=0.0),
            )
            for a, spread in enumerate(cfg.pivot_spreads)
        ]

    def _calibrate(self, spec: StepSpec, role: str) -> dict[str, Any]:
        cfg, b = self.cfg, self.b_tip[role]
        motions = self._motions(spec.number)
        widest = max(motions, key=lambda m: m.spread)
        samples = np.linspace(0.0, widest.duration, 16)
        T_neutral = self._place(
            role,
            divot_candidates(self.entry_cam),
            lambda T: [widest.pose(T, b, t) for t in samples],
        )
        n = max(round(cfg.pivot_duration * cfg.fps), 12)
        bar = self._bar(f"{spec.number} pivot {self.names[role]}", n)

        statuses: list[dict[str, int]] = []

        def track(motion: PivotMotion) -> Array:
            poses, counts = self._tracked(role, lambda t: motion.pose(T_neutral, b, t), n, bar)
            statuses.append(counts)
            return poses

        try:
            r, attempts = pivot_with_retries(
                track, motions, self.names[role], cfg.pivot_method, cfg.pivot_min_spread,
                cfg.seed,
            )  # fmt: skip
        finally:
            bar.close()
        out = {"marker": self.names[role], **pivot_result_dict(r, attempts)}
        for record, counts in zip(out["attempts"], statuses):
            record["statuses"] = counts
        if role == "tool":
            out.update(self._spin(spec, T_neutral, r.tip_offset))
        return out

    def _spin(self, spec: StepSpec, T_neutral: Array, tip: Array) -> dict[str, Any]:
        """The bit in a sleeve (at the divot), the handpiece spun about it: the drill axis."""
        cfg = self.cfg
        axis_cam = T_neutral[:3, :3] @ self.world.T_tool_tip[:3, 2]  # the physical bit
        spin = SleeveSpin(cfg.spin_duration, cfg.spin_angle, seed=cfg.seed)
        n = max(round(cfg.spin_duration * cfg.fps), 12)
        bar = self._bar(f"{spec.number} sleeve spin {self.names['tool']}", n)
        try:
            poses, _ = self._tracked(
                "tool", lambda t: spin.pose(T_neutral, self.b_tip["tool"], axis_cam, t), n, bar
            )
        finally:
            bar.close()
        return fit_spin_axis(poses, tip).to_dict(tip)

    # --- steps 8–10 ---------------------------------------------------------------------

    def _fiducial_truth(self, index: int) -> Array:
        """Where the digitizer tip really rests on bead ``index`` (1-based), ct [m]: the bead
        centre plus a seeded localisation error of RMS ``fle``."""
        plan = self.world.phantom.plan
        name = plan.fiducial_names[index - 1]
        rng = np.random.default_rng((self.cfg.seed, 77, index))
        return plan.fiducials[name] + rng.normal(size=3) * self.cfg.fle / math.sqrt(3.0)

    def _digitize(self, spec: StepSpec, index: int) -> dict[str, Any]:
        cfg, world = self.cfg, self.world
        p_ct = self._fiducial_truth(index)
        p_dtip = np.asarray(self.case.result("calibrate_digitizer_tip")["tip_mm"]) * MM
        T_cam_ct = world.T_cam_ct(self.t)
        T_ct_hold = se3.invert(T_cam_ct) @ self._place("digitizer", se3.apply(T_cam_ct, p_ct)[None])
        b = self.b_tip["digitizer"]
        tremor = self._tremor(spec.number, amplitude=0.03e-3)
        dig = Digitizer(
            p_dtip, window=cfg.digitize_window, max_motion=cfg.digitize_max_motion,
            accepted=(MarkerStatus.OK, MarkerStatus.PARTIAL),
        )  # fmt: skip
        counts: dict[str, int] = {}
        n_settle = round(cfg.digitize_settle * cfg.fps)
        bar = self._bar(f"{spec.number} digitize PLM{index}", n_settle + cfg.digitize_window)
        refusals, last_reason, t0, point = 0, "", self.t, None
        try:
            for k in range(n_settle + cfg.digitize_max_frames):
                s = min((self.t - t0) / max(cfg.digitize_settle, 1e-9), 1.0)
                T = world.T_cam_ct(self.t) @ T_ct_hold  # the tip rests on the moving bead
                T = about_tip(
                    T, b, np.eye(3), -T[:3, :3] @ b / np.linalg.norm(b) * 0.015 * (1 - s) ** 2
                )
                T = tremor.apply(T, b, self.t, pivot_fixed=s >= 1.0)
                res = self._frame({"digitizer": T})
                bar.update(1)
                if k < n_settle:
                    continue
                pat, tip = self._marker(res, "patient"), self._marker(res, "digitizer")
                for mp in (pat, tip):
                    key = f"{mp.name}:{mp.status.value}"
                    counts[key] = counts.get(key, 0) + 1
                dig.add(pat, tip)
                if not dig.ready:
                    continue
                try:
                    point = dig.result()
                    break
                except DigitizationError as exc:
                    refusals, last_reason = refusals + 1, str(exc)
        finally:
            bar.close()
        if point is None:
            raise DigitizationError(
                field=f"PLM{index}",
                value=f"no still window in {cfg.digitize_max_frames} frames (last: {last_reason})",
                expected="the digitizer held still on the bead",
            )
        return {
            "fiducial": self.case.plan.fiducial_names[index - 1],
            "point_mm": _mm(point.point),
            "jitter_rms_mm": float(point.jitter_rms * 1e3),
            "jitter_max_mm": float(point.jitter_max * 1e3),
            "n_frames": point.n_frames,
            "frames": k + 1,
            "refused_windows": refusals,
            "statuses": counts,
        }

    # --- registration -------------------------------------------------------------------

    def _register(self, spec: StepSpec) -> dict[str, Any]:
        plan = self.case.plan
        names = plan.fiducial_names
        redone: list[str] = []
        while True:
            try:
                reg = Registration.fit(
                    plan.fiducial_points(), self.case.digitized_points(), names,
                    max_fre=self.cfg.max_fre,
                )  # fmt: skip
                break
            except RegistrationError:
                if redone:
                    raise
                worst = Registration.fit(plan.fiducial_points(), self.case.digitized_points()).worst
                redone.append(names[worst])
                sid = f"digitize_plm{worst + 1}"
                self.run_step(self.case.procedure.spec(sid))
        implant = plan.implant()
        fle = reg.estimated_fle()
        return {
            "T_ct_patient_mm": se3.to_mm(reg.T_ct_patient).tolist(),
            "fre_mm": float(reg.fre * 1e3),
            "fre_per_fiducial_mm": {n: float(v * 1e3) for n, v in zip(names, reg.fre_per_fiducial)},
            "condition": float(reg.condition),
            "fle_estimated_mm": float(fle * 1e3),
            "tre_entry_mm": float(reg.predicted_tre(implant.entry, fle) * 1e3),
            "tre_apex_mm": float(reg.predicted_tre(implant.apex, fle) * 1e3),
            "redigitized": redone,
        }


__all__ = [
    "ProcedureOutcome",
    "ProcedureRunner",
    "RunnerConfig",  # re-exported from navigation.procedure.config
    "T_tool_tip_from_case",
    "chain_from_case",
]
