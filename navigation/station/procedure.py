"""The procedure walked from the station's page (issue 15 §2): one
:class:`~navigation.procedure.session.ProcedureSession` per station, fed the page's operator
events and the tracking loop's frames, its progress turned into page messages.

:class:`StationProcedure` is thread-safe (one lock): the server's event loop calls
:meth:`~StationProcedure.on_text` with a client's message (an event, see
:mod:`navigation.station.operator_events`), the tracking loop calls
:meth:`~StationProcedure.track` with every frame.  Each completed step is saved to the case
by the session itself, as ``dentnav case step`` saves it.  Both answer with the messages to
send:

* ``{"type": "procedure", ...}`` to every client (:meth:`~StationProcedure.message`): the
  steps and their state, the activity in progress with its live figures, what the session
  waits for, a refusal and the step to redo, each done step's figures (mm, degrees), the
  plan, and whether navigation is ready;
* ``{"type": "procedure_error", "event": NAME, "error": TEXT}`` to the sender of a bad or
  refused event, and to every client when the frames make a step fail (a marker never
  recognised, no still window).  Never a traceback: an unexpected exception is logged by
  its type and reported as an internal error.

Live figures (``live``), sent every :attr:`~StationProcedure.every` frames of an activity:

* recognition: frames watched, ok in a row / needed;
* pivot: ok poses collected, and once there are :data:`LIVE_MIN_POSES`, the residual RMS
  and rotation spread of an algebraic fit of the poses so far (the step's own result is the
  robust fit of ``FinishPivot``); the sleeve spin: poses collected;
* digitization: frames in the averaging window, and the jitter [mm] — the RMS distance of
  the per-frame digitizer tip (eq. 2, patient-marker frame) from its mean over the window,
  the figure the step saves as ``jitter_rms_mm`` when the window is still (the message of
  the frame that completes the step carries that frame's live figures).
"""

from __future__ import annotations

import collections
import logging
import math
import threading
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import numpy as np

from navigation.calibration.digitize import tip_in_patient
from navigation.calibration.pivot import calibrate_pivot
from navigation.markers.geometry import MarkerGeometry
from navigation.markers.pose import MarkerStatus
from navigation.procedure.config import ProcedureConfig
from navigation.procedure.session import ProcedureSession
from navigation.procedure.steps import Digitization, Recognition, TipCalibration
from navigation.station.operator_events import decode, is_event_message, parse_event
from navigation.tracking.pose_source import PoseFrame
from planning.case import Case
from planning.errors import DentnavError
from planning.procedure import StepSpec

log = logging.getLogger("dentnav.station")
MM = 1e-3
#: Ok poses before the live pivot fit is shown.
LIVE_MIN_POSES = 8
#: The figures of each done step the page shows (key prefix → result keys); never the
#: patient record.
SUMMARY = {
    "install_patient_marker": ("marker", "mount", "n_leds"),
    "recognise_": ("marker", "frames", "rms_mm", "distance_mm"),
    "calibrate_": ("marker", "tip_mm", "rms_mm", "spread_deg", "verdict", "n_poses",
                   "n_inliers", "axis_rms_deg"),
    "digitize_plm": ("fiducial", "point_mm", "jitter_rms_mm", "jitter_max_mm", "n_frames"),
    "registration": ("fre_mm", "fre_per_fiducial_mm", "tre_entry_mm", "tre_apex_mm",
                     "fle_estimated_mm", "redigitized"),
}  # fmt: skip


class Intent(NamedTuple):
    """What the procedure asks of the operator's hands now (for a simulated operator).

    step: the step of the activity in progress, else the case's next step (``None`` when
    complete); capture: ``pivot`` or ``spin`` while poses are being captured, else ``None``;
    attempt: the pivot attempt (0-based); spread: the attempt's target spread [rad] or
    ``None``; seq: changes whenever the activity changes (a new motion starts).
    """

    step: str | None
    capture: str | None = None
    attempt: int = 0
    spread: float | None = None
    seq: int = 0


def _round(v: Any) -> Any:
    if isinstance(v, float):
        return round(v, 4)
    if isinstance(v, list):
        return [_round(x) for x in v]
    if isinstance(v, dict):
        return {k: _round(x) for k, x in v.items()}
    return v


def summary(step: str, result: Mapping[str, Any]) -> dict[str, Any]:
    """The figures of one done step the page shows (:data:`SUMMARY`), rounded to 0.1 µm."""
    if step == "patient_information":
        return {"entered": True}  # no identifier leaves the case
    keys = next((k for p, k in SUMMARY.items() if step.startswith(p)), ())
    return {k: _round(result[k]) for k in keys if k in result}


def plan_summary(case: Case) -> dict[str, Any]:
    """The plan as the page shows it: site, fiducials and the first implant (mm)."""
    imp = case.plan.implant()
    return {
        "site": str(imp.site),
        "fiducials": list(case.plan.fiducial_names),
        "diameter_mm": round(float(imp.diameter) / MM, 2),
        "length_mm": round(float(imp.length) / MM, 2),
        "drill_depth_mm": round(float(imp.drill_depth) / MM, 2),
        "entry_mm": [round(float(x) / MM, 2) for x in imp.entry],
        "apex_mm": [round(float(x) / MM, 2) for x in imp.apex],
    }


class StationProcedure:
    """The station's procedure session (module docstring).

    Args:
        case: the case (with its plan); its steps are saved as they complete.
        markers: role (``patient``, ``digitizer``, ``tool``) → marker geometry.
        config: how strict the steps are.
        every: frames between two live messages of an activity (≥ 1).
        on_step: called with ``(spec, result)`` after a step is saved (e.g. to switch the
            guidance to the case's chain once the procedure is complete).
    """

    def __init__(
        self,
        case: Case,
        markers: Mapping[str, MarkerGeometry],
        config: ProcedureConfig | None = None,
        *,
        every: int = 4,
        on_step: Callable[[StepSpec, dict[str, Any]], None] | None = None,
    ) -> None:
        self.session = ProcedureSession(case, markers, config)
        self.case, self.every, self.on_step = case, max(int(every), 1), on_step
        self._lock = threading.Lock()
        self._frames = 0  #: frames of the activity in progress
        self._seq = 0
        self._activity_id: tuple[int, int] | None = None  # (activity, capture) identity
        self._tips: collections.deque[np.ndarray] = collections.deque()
        self._last: dict[str, Any] = {"refused": None, "redo": None, "done": None}
        self._live_fit: dict[str, Any] = {}
        self._hint: str | None = None
        self.plan = plan_summary(case)

    # --- inputs ---------------------------------------------------------------------------

    def on_text(self, text: str) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
        """A client's text message → ``(message to every client, reply to the sender)``;
        ``(None, None)`` when the message is not an operator event (another handler's)."""
        try:
            msg = decode(text)
        except DentnavError:
            return None, None
        if not is_event_message(msg):
            return None, None
        name = str(msg["type"])
        try:
            event = parse_event(msg)
            with self._lock:
                progress = self.session.handle(event)
                self._after(progress)
                out = self._message()
        except DentnavError as exc:
            return self._refresh(), {"type": "procedure_error", "event": name, "error": str(exc)}
        except Exception as exc:  # never a traceback to the page
            log.error("procedure event %s failed: %s", name, type(exc).__name__)
            err = f"internal error ({type(exc).__name__}) handling {name}"
            return self._refresh(), {"type": "procedure_error", "event": name, "error": err}
        return out, None

    def track(self, frame: PoseFrame) -> list[dict[str, Any]]:
        """One frame of the tracking loop → the messages to send every client (none on most
        frames; a progress message every :attr:`every` frames of an activity, at once when
        a step completes or fails)."""
        with self._lock:
            act = self.session.activity
            try:
                self._live(frame)
                progress = self.session.track(frame)
            except DentnavError as exc:
                err = {"type": "procedure_error", "event": "frames", "error": str(exc)}
                self._last.update(refused=str(exc), redo=None, done=None)
                return [self._message(), err]
            self._frames += 1
            if progress.done is not None:  # with the live figures of the frame that did it
                self._after(progress)
                final = self._live_figures(act) if isinstance(act, Digitization) else None
                return [{**self._message(), "live": final}]
            if act is not None and self._frames % self.every == 0:
                return [self._message()]
        return []

    # --- what the page and the hands see -------------------------------------------------

    def message(self) -> dict[str, Any]:
        """The ``procedure`` message of the present state (sent to a client on connect)."""
        with self._lock:
            return self._message()

    def intent(self) -> Intent:
        """What the operator is asked to do now (:class:`Intent`)."""
        with self._lock:
            s = self.session
            act = s.activity
            step = s.step.id if s.step is not None else None
            if step is None:
                nxt = self.case.next_step
                step = nxt.id if nxt is not None else None
            self._track_activity(act)
            if isinstance(act, TipCalibration) and act.capture is not None:
                capture = "spin" if act.tip is not None else "pivot"
                return Intent(step, capture, len(act.attempts.attempts), act.target, self._seq)
            return Intent(step, None, 0, None, self._seq)

    # --- internals (under the lock) -------------------------------------------------------

    def _refresh(self) -> dict[str, Any]:
        with self._lock:
            return self._message()

    def _after(self, progress: Any) -> None:
        done = progress.done
        self._hint = progress.waiting if progress.refused else None  # what to redo
        self._last = {
            "refused": progress.refused,
            "redo": progress.redo,
            "done": None if done is None else done.id,
        }
        if done is not None and self.on_step is not None:
            self.on_step(done, self.case.result(done.id))

    def _track_activity(self, act: Any) -> None:
        """Bump :attr:`_seq` when the activity (or its capture) changes."""
        key = None if act is None else (id(act), id(getattr(act, "capture", None)))
        if key != self._activity_id:
            self._activity_id, self._seq = key, self._seq + 1
            self._tips.clear()
            self._live_fit, self._frames = {}, 0

    def _live(self, frame: PoseFrame) -> None:
        """Before the session consumes ``frame``: the digitizer tip for the live jitter."""
        act = self.session.activity
        self._track_activity(act)
        if not isinstance(act, Digitization):
            return
        pat, dig = (frame.poses.get(n) for n in act.names)
        ok = (MarkerStatus.OK, MarkerStatus.PARTIAL)
        if pat is None or dig is None or not (pat.has_pose and dig.has_pose):
            return
        if pat.status not in ok or dig.status not in ok:
            return
        p = tip_in_patient(pat.T_cam_marker, dig.T_cam_marker, act.digitizer.p_dtip)
        self._tips.append(p)
        while len(self._tips) > act.digitizer.window:
            self._tips.popleft()

    def _live_figures(self, act: Any = None) -> dict[str, Any] | None:
        act = self.session.activity if act is None else act
        if isinstance(act, Recognition):
            return {"kind": "recognition", "marker": act.name, "frames": act.frames,
                    "ok_in_a_row": len(act.run), "need": act.need}  # fmt: skip
        if isinstance(act, TipCalibration):
            cap = act.capture
            attempt = len(act.attempts.attempts) + 1
            if cap is None:
                kind = "spin_wait" if act.tip is not None else "pivot_wait"
                return {"kind": kind, "marker": act.name, "attempt": attempt}
            kind = "spin" if act.tip is not None else "pivot"
            out: dict[str, Any] = {"kind": kind, "marker": act.name, "poses": len(cap.poses),
                                   "attempt": attempt, "rms_mm": None, "spread_deg": None}  # fmt: skip
            if kind == "pivot" and len(cap.poses) >= LIVE_MIN_POSES:
                out.update(self._pivot_fit(cap.stack()))
            return out
        if isinstance(act, Digitization):
            jitter = None
            if len(self._tips) >= 2:
                pts = np.array(self._tips)
                d = np.linalg.norm(pts - pts.mean(axis=0), axis=1)
                jitter = round(math.sqrt(float(np.mean(d**2))) / MM, 4)
            return {"kind": "digitization", "fiducial": act.fiducial,
                    "window_frames": act.digitizer.n_frames, "window": act.digitizer.window,
                    "jitter_mm": jitter, "refused_windows": act.refusals}  # fmt: skip
        return None

    def _pivot_fit(self, poses: np.ndarray) -> dict[str, Any]:
        """Residual RMS and spread of an algebraic fit of ``poses`` (refit every 4 poses)."""
        n = len(poses)
        if self._live_fit.get("n") is None or n - self._live_fit["n"] >= 4:
            try:
                r = calibrate_pivot(poses, "algebraic", min_spread=0.0)
                fit = {"rms_mm": round(r.rms / MM, 4),
                       "spread_deg": round(math.degrees(r.rotation_spread), 2)}  # fmt: skip
            except DentnavError:
                fit = {"rms_mm": None, "spread_deg": None}
            self._live_fit = {"n": n, **fit}
        return {k: v for k, v in self._live_fit.items() if k != "n"}

    def _message(self) -> dict[str, Any]:
        s, case = self.session, self.case
        self._track_activity(s.activity)
        state = case.state.state
        steps = [{"id": p.id, "number": p.number, "title": p.title, "state": state[p.id].value}
                 for p in case.procedure.steps]  # fmt: skip
        results = {
            p.id: summary(p.id, case.result(p.id))
            for p in case.procedure.steps
            if state[p.id].value == "done"
        }
        nxt = case.next_step
        return {
            "type": "procedure",
            "steps": steps,
            "active": s.step.id if s.step is not None else None,
            "next": None if nxt is None else nxt.id,
            "waiting": self._hint if self._hint and s.activity is None else s.waiting,
            "live": self._live_figures(),
            "results": results,
            "plan": self.plan,
            "complete": nxt is None,
            **self._last,
        }


__all__ = ["LIVE_MIN_POSES", "SUMMARY", "Intent", "StationProcedure", "plan_summary", "summary"]
