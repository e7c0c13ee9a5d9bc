"""The procedure of a case driven by operator events and tracking results (paper IV).

:class:`ProcedureSession` is built once per case and then fed, in any order the step graph
allows, :mod:`operator events <navigation.procedure.events>` (:meth:`~ProcedureSession.handle`)
and frames (:meth:`~ProcedureSession.track`: a
:class:`~navigation.tracking.tracker.TrackingResult` or a
:class:`~navigation.tracking.pose_source.PoseFrame` from any source — the tracker on cameras or
on the simulator, a recording, an NDI tracker).  It knows nothing of where the frames come
from or who operates: a person at ``dentnav case step``, an API call, or the simulated
operator of :mod:`navigation.sim.operator`.

Each completed step is saved to the :class:`~planning.case.Case` at once (atomically), with
``t_end_s`` (the source's clock when it completed), ``frames_rendered`` (the frames the step
consumed since the previous step ended, its approach included) and ``wall_s``.  A case is
resumable as it stands: a new session on a reopened case continues at its next step.

The registration's predicted TRE (``tre_entry_mm``, ``tre_apex_mm``: RMS; ``…_95_mm``: the
radius holding 95 %; ``…_cov_mm2``: the 3×3 covariance in ``ct``) is Fitzpatrick's with the
modelled FLE (``…_fle_mm``) plus the errors all fiducials share (``tre_shared``: the
digitizer's tip calibration, the patient frame's stated bias, the stent's stated reseat;
:mod:`navigation.calibration.tre_shared`).

=====  ==============================  ========================================================
step   events                          result (mm, degrees — file units)
=====  ==============================  ========================================================
1      ``InstallPatientMarker``        ``marker``, ``mount``, ``n_leds``
2      ``EnterPatient``                :class:`~planning.patient.PatientInfo`
3–5    ``RecogniseMarker`` + frames    ``marker``, ``frames``, ``rms_mm``, ``leds_used`` …
6–7    ``StartPivot`` + frames +       :func:`~navigation.calibration.pivot.calibrate_pivot`:
       ``FinishPivot`` (retried when   ``tip_mm``, ``rms_mm``, ``spread_deg``, ``verdict``,
       refused); step 7 then           ``attempts``; the handpiece also ``axis``,
       ``StartSpin`` + frames +        ``T_marker_tip_mm`` (drill axis from the sleeve spin)
       ``FinishSpin``
8..    ``CapturePLM`` + frames         ``point_mm`` (patient-marker frame), jitter
last   ``AcceptRegistration``          ``T_ct_patient_mm``, ``fre_mm``, ``tre_entry_mm`` …;
                                       over ``max_fre`` refused: re-digitize the worst PLM
=====  ==============================  ========================================================
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from navigation.calibration.registration import Registration
from navigation.calibration.tre_shared import (
    SHARED_TERMS,
    digitizer_tip_covariance,
    radius_95,
    rigid_error_covariance,
    total_covariance,
)
from navigation.guidance.uncertainty import registration_covariance
from navigation.markers.geometry import MarkerGeometry
from navigation.procedure import events as ev
from navigation.procedure.config import ProcedureConfig
from navigation.procedure.steps import Digitization, Poses, Recognition, TipCalibration
from navigation.tracking.pose_source import PoseFrame
from planning import se3
from planning.case import Case
from planning.errors import CaseError, InputError, ProcedureOrderError, RegistrationError
from planning.procedure import StepSpec, StepState

if TYPE_CHECKING:  # pragma: no cover - typing only
    from navigation.tracking.tracker import TrackingResult

MM = 1e-3
RECOGNISE = {ev.Role.PATIENT: "recognise_patient_marker",
             ev.Role.DIGITIZER: "recognise_digitizer_marker",
             ev.Role.TOOL: "recognise_handpiece_marker"}  # fmt: skip
CALIBRATE = {ev.Role.DIGITIZER: "calibrate_digitizer_tip", ev.Role.TOOL: "calibrate_handpiece_tip"}


def plm_index(case: Case, name: str) -> int:
    """The 1-based index of fiducial ``name`` (the plan's name, or ``PLM<i>``)."""
    names = list(case.plan.fiducial_names) if case.plan is not None else []
    n = case.procedure.n_fiducials
    if name in names:
        return names.index(name) + 1
    tail = name.upper().removeprefix("PLM")
    if name.upper().startswith("PLM") and tail.isdigit() and 1 <= int(tail) <= n:
        return int(tail)
    raise InputError(
        field="fiducial", value=name, expected="one of " + ", ".join(names or [f"PLM1..PLM{n}"])
    )


class ProcedureSession:
    """Runs the steps of ``case`` from events and frames (module docstring).

    Args:
        case: the patient case (with its plan); every completed step is saved to it.
        markers: role (``patient``, ``digitizer``, ``tool``) → marker geometry; the
            names are the keys of the tracking results.
        config: how strict the steps are.
        clock: the source's time [s] stored as ``t_end_s`` when a step completes (default:
            the timestamp of the last frame, or the case's last ``t_end_s``).
    """

    def __init__(
        self,
        case: Case,
        markers: Mapping[str, MarkerGeometry],
        config: ProcedureConfig | None = None,
        *,
        clock: Callable[[], float] | None = None,
    ) -> None:
        if case.plan is None:
            raise CaseError(field="case plan", value="none", expected="a case with a plan")
        missing = [r.value for r in ev.Role if r.value not in markers]
        if missing:
            raise InputError(field="markers", value=sorted(markers), expected=f"roles {missing}")
        self.case, self.config = case, config or ProcedureConfig()
        self.markers = {ev.Role(r): markers[r.value] for r in ev.Role}
        done = [r.get("t_end_s", 0.0) for r in case.state.results.values()]
        self.last_t = float(max(done, default=0.0))
        self.clock = clock or (lambda: self.last_t)
        self.activity: Recognition | TipCalibration | Digitization | None = None
        self.step: StepSpec | None = None  #: the step the activity belongs to
        self.refused_registration: str | None = None
        self.redigitized: list[str] = []
        self._since_step, self._wall = 0, time.perf_counter()
        self._handlers: dict[type, Callable[[Any], ev.Progress]] = {
            ev.InstallPatientMarker: self._install, ev.EnterPatient: self._patient,
            ev.RecogniseMarker: self._recognise, ev.StartPivot: self._start_pivot,
            ev.FinishPivot: self._finish_pivot, ev.StartSpin: self._start_spin,
            ev.FinishSpin: self._finish_spin, ev.CapturePLM: self._capture_plm,
            ev.AcceptRegistration: self._register, ev.Cancel: self._cancel,
        }  # fmt: skip

    def name(self, role: ev.Role | str) -> str:
        """The marker name (tracking key) of ``role``."""
        return self.markers[ev.Role(role)].name

    # --- inputs -------------------------------------------------------------------------

    def handle(self, event: ev.Event) -> ev.Progress:
        """Apply one operator event; raises :class:`ProcedureOrderError` when it does not
        fit the step graph or the activity in progress."""
        handler = self._handlers.get(type(event))
        if handler is None:
            raise InputError(field="event", value=type(event).__name__,
                             expected="a navigation.procedure.events event")  # fmt: skip
        return handler(event)

    def _require_idle(self, event: str) -> None:
        if self.activity is not None:
            raise ProcedureOrderError(field=f"event {event}", value=f"during {self.step.id}",
                                      expected=f"{self.waiting} first")  # fmt: skip

    def track(self, frame: TrackingResult | PoseFrame) -> ev.Progress:
        """Consume one frame: the marker poses of a tracking result or of a pose frame."""
        poses: Poses = frame.poses if isinstance(frame, PoseFrame) else frame.markers
        self.last_t = float(frame.timestamp)
        self._since_step += 1
        if self.activity is None:
            return ev.Progress(waiting=self.waiting)
        try:
            result = self.activity.feed(poses)
        except Exception:
            self._reset()
            raise
        if result is None:
            return ev.Progress(waiting=self.waiting)
        spec = self.step
        self._reset()
        return self._complete(spec, result)

    @property
    def waiting(self) -> str:
        """What the session waits for, in words."""
        if isinstance(self.activity, TipCalibration):
            return self.activity.waiting
        if isinstance(self.activity, Digitization):
            return f"frames of the digitizer on {self.activity.fiducial}"
        if self.activity is not None:
            return f"frames of marker {self.activity.name}"
        nxt = self.case.next_step
        return (
            "nothing (the procedure is complete)" if nxt is None else f"step {nxt.number} {nxt.id}"
        )

    # --- bookkeeping --------------------------------------------------------------------

    def _reset(self) -> None:
        self.activity = self.step = None

    def _begin(self, step: str, event: str) -> StepSpec:
        self._require_idle(event)
        spec = self.case.procedure.spec(step)
        self.case.state.check_can_run(step)
        self.step = spec
        return spec

    def _complete(self, spec: StepSpec, result: dict[str, Any]) -> ev.Progress:
        result["t_end_s"] = round(self.clock(), 6)
        result["frames_rendered"] = self._since_step
        result["wall_s"] = round(time.perf_counter() - self._wall, 3)
        self.case.complete(spec.id, result)
        if spec.id.startswith("digitize_plm") and self.refused_registration is not None:
            self.redigitized.append(result["fiducial"])
        self._since_step, self._wall = 0, time.perf_counter()
        return ev.Progress(spec, self.case.result(spec.id), self.waiting)

    def _cancel(self, e: ev.Cancel) -> ev.Progress:
        self._reset()
        return ev.Progress(waiting=self.waiting)

    # --- steps 1–5 ----------------------------------------------------------------------

    def _install(self, e: ev.InstallPatientMarker) -> ev.Progress:
        spec = self._begin("install_patient_marker", "InstallPatientMarker")
        m = self.markers[ev.Role.PATIENT]
        self.step = None
        return self._complete(spec, {"marker": m.name, "mount": e.mount, "n_leds": m.n_leds})

    def _patient(self, e: ev.EnterPatient) -> ev.Progress:
        spec = self._begin("patient_information", "EnterPatient")
        self.step = None
        self.case.set_patient(e.patient)
        self._since_step, self._wall = 0, time.perf_counter()
        return ev.Progress(spec, self.case.result(spec.id), self.waiting)

    def _recognise(self, e: ev.RecogniseMarker) -> ev.Progress:
        role = ev.Role(e.role)
        self._begin(RECOGNISE[role], "RecogniseMarker")
        m = self.markers[role]
        self.activity = Recognition(m.name, role.value, m.n_leds, self.config)
        return ev.Progress(waiting=self.waiting)

    # --- steps 6–7 ----------------------------------------------------------------------

    def _start_pivot(self, e: ev.StartPivot) -> ev.Progress:
        role = ev.Role(e.role)
        if role not in CALIBRATE:
            raise InputError(field="StartPivot.role", value=role.value,
                             expected="digitizer or tool")  # fmt: skip
        cal = self.activity
        again = isinstance(cal, TipCalibration) and cal.capture is None and cal.tip is None
        if not (again and self.step.id == CALIBRATE[role]):
            self._begin(CALIBRATE[role], "StartPivot")
            cal = self.activity = TipCalibration(self.name(role), self.config, role is ev.Role.TOOL)
        cal.start_pivot(e.target_spread)
        return ev.Progress(waiting=self.waiting)

    def _tip_calibration(self, event: str, spin: bool) -> TipCalibration:
        """The calibration whose pivot (``spin`` false) or spin is being captured."""
        cal = self.activity
        if not (isinstance(cal, TipCalibration) and cal.capture is not None
                and (cal.tip is not None) == spin):  # fmt: skip
            what = "spin" if spin else "pivot"
            raise ProcedureOrderError(field=f"event {event}", value=f"no {what} in progress",
                                      expected=f"Start{what.capitalize()} first")  # fmt: skip
        return cal

    def _finish_pivot(self, e: ev.FinishPivot) -> ev.Progress:
        cal = self._tip_calibration("FinishPivot", spin=False)
        try:
            result, refused = cal.finish_pivot()
        except Exception:
            self._reset()
            raise
        if result is None:
            return ev.Progress(waiting=self.waiting, refused=refused)
        spec = self.step
        self._reset()
        return self._complete(spec, result)

    def _start_spin(self, e: ev.StartSpin) -> ev.Progress:
        cal = self.activity
        if not (isinstance(cal, TipCalibration) and cal.tip is not None and cal.capture is None):
            raise ProcedureOrderError(field="event StartSpin", value="no handpiece tip yet",
                                      expected="a pivot of the handpiece (StartPivot, FinishPivot)")  # fmt: skip
        cal.start_spin()
        return ev.Progress(waiting=self.waiting)

    def _finish_spin(self, e: ev.FinishSpin) -> ev.Progress:
        result = self._tip_calibration("FinishSpin", spin=True).finish_spin()  # may be redone
        spec = self.step
        self._reset()
        return self._complete(spec, result)

    # --- steps 8.. and the registration -------------------------------------------------

    def _capture_plm(self, e: ev.CapturePLM) -> ev.Progress:
        i = plm_index(self.case, e.name)
        self._begin(f"digitize_plm{i}", "CapturePLM")
        p_dtip = np.asarray(self.case.result("calibrate_digitizer_tip")["tip_mm"]) * MM
        names = (self.name(ev.Role.PATIENT), self.name(ev.Role.DIGITIZER))
        fiducial = self.case.plan.fiducial_names[i - 1]
        self.activity = Digitization(fiducial, i, p_dtip, names, self.config, self._since_step)
        return ev.Progress(waiting=self.waiting)

    def _register(self, e: ev.AcceptRegistration) -> ev.Progress:
        spec = self._begin("registration", "AcceptRegistration")
        self.step = None
        plan = self.case.plan
        names = plan.fiducial_names
        points = self.case.digitized_points()
        try:
            reg = Registration.fit(plan.fiducial_points(), points, names,
                                   max_fre=self.config.max_fre)  # fmt: skip
        except RegistrationError as exc:
            if self.redigitized:
                raise
            worst = Registration.fit(plan.fiducial_points(), points).worst
            self.refused_registration = str(exc)
            return ev.Progress(waiting=f"CapturePLM {names[worst]} (re-digitize)",
                               refused=str(exc), redo=f"digitize_plm{worst + 1}")  # fmt: skip
        implant = plan.implant()
        fle_fre, fle_model = reg.estimated_fle(), self._fle_model(len(names))
        fle = max(fle_fre, fle_model)
        result = {
            "T_ct_patient_mm": se3.to_mm(reg.T_ct_patient).tolist(),
            "fre_mm": float(reg.fre * 1e3),
            "fre_per_fiducial_mm": {n: float(v * 1e3) for n, v in zip(names, reg.fre_per_fiducial)},
            "condition": float(reg.condition),
            "fle_estimated_mm": float(fle_fre * 1e3),
            "fle_model_mm": float(fle_model * 1e3),
            "fle_used_mm": float(fle * 1e3),
            **self._tre(reg, fle, {"entry": implant.entry, "apex": implant.apex}),
            "redigitized": list(self.redigitized),
        }
        self.refused_registration, self.redigitized = None, []
        return self._complete(spec, result)

    def _tre(self, reg: Registration, fle: float, targets: Mapping[str, Any]) -> dict[str, Any]:
        """The predicted TRE at each target (ct): Fitzpatrick's with ``fle`` plus the shared
        terms (:mod:`navigation.calibration.tre_shared`), as RMS and 95 % radius [mm]."""
        c = self.config
        n = reg.n
        tip = self.case.result("calibrate_digitizer_tip")
        if "tip_cov_mm2" in tip:
            cov_b = np.asarray(tip["tip_cov_mm2"], dtype=float) * 1e-6
        else:  # a case calibrated before the covariance was stored: its view-dependent floor
            cov_b = (tip["rms_mm"] * 1e-3) ** 2 / 3.0 * np.eye(3)
        holds = [self.case.result(f"digitize_plm{i}").get("R_patient_digitizer")
                 for i in range(1, n + 1)]  # fmt: skip
        if all(h is not None for h in holds):
            tip_pat = digitizer_tip_covariance(np.asarray(holds, dtype=float), cov_b)
        else:
            tip_pat = np.trace(cov_b) / 3.0 * np.eye(3)
        R = reg.T_ct_patient[:3, :3]
        centre_pat = np.asarray(self.markers[ev.Role.PATIENT].leds, dtype=float).mean(axis=0)
        centre_ct = reg.points_ct.mean(axis=0)
        out: dict[str, Any] = {}
        shared_out: dict[str, dict[str, float]] = {k: {} for k in SHARED_TERMS}
        for key, target in targets.items():
            p = np.asarray(target, dtype=float)
            p_pat = se3.apply(se3.invert(reg.T_ct_patient), p)
            shared = {
                "digitizer_tip": R @ tip_pat @ R.T,
                "patient_marker": R @ rigid_error_covariance(
                    p_pat, centre_pat, c.patient_rotation_spec, c.patient_translation_spec
                ) @ R.T,
                "stent_reseat": rigid_error_covariance(
                    p, centre_ct, c.stent_reseat_angle_spec / math.sqrt(3.0),
                    c.stent_reseat_spec / math.sqrt(3.0),
                ),
            }  # fmt: skip
            fitz = registration_covariance(reg.points_ct, p, fle)
            cov = total_covariance(fitz, shared)
            out[f"tre_{key}_mm"] = float(math.sqrt(np.trace(cov)) * 1e3)
            out[f"tre_{key}_95_mm"] = float(radius_95(cov) * 1e3)
            out[f"tre_{key}_fle_mm"] = float(reg.predicted_tre(p, fle) * 1e3)
            out[f"tre_{key}_cov_mm2"] = [[float(x * 1e6) for x in row] for row in cov]
            for name, v in shared.items():
                shared_out[name][f"{key}_mm"] = float(math.sqrt(np.trace(v)) * 1e3)
        out["tre_shared"] = shared_out
        return out

    def _fle_model(self, n: int) -> float:
        """The fiducials' modelled FLE [m], 3-D RMS: seating (the digitizer's stated σ per
        axis), each point's jitter averaged over its window, CT localisation."""
        c = self.config
        jitter2 = [
            (self.case.result(f"digitize_plm{i}")["jitter_rms_mm"] * 1e-3) ** 2
            / max(1, self.case.result(f"digitize_plm{i}")["n_frames"])
            for i in range(1, n + 1)
        ]
        return math.sqrt(3 * c.seating_spec**2 + float(np.mean(jitter2)) + c.ct_fle**2)

    def done(self, step: str) -> bool:
        """Whether ``step`` is done (and still valid) in the case."""
        return self.case.state.state[step] is StepState.DONE


__all__ = ["ProcedureSession", "plm_index"]
