"""``dentnav navigate --mode robot``: the simulated robot-held drilling behind the station.

:class:`RobotStationSource` is both the station's frame feed and its
:class:`~navigation.station.control.RobotControl`: the closed-loop trial of
:mod:`robot.sim.closed_loop` is prepared (hand-eye calibration, tracking, registration with
the robot-held tip, reachability; about 5 s), then every :meth:`~RobotStationSource.read`
advances the 1 kHz :class:`~robot.loop.DrillLoop` by one camera period (``1/rate``: 21
ticks at 48 Hz) and returns the tracker's latest marker poses at the robot's clock, so the
station's tracking thread steps the robot at camera rate (the server paces it to wall time).
The page's commands go to the supervisor between two ticks (a lock per tick):

* **hold**: :meth:`~robot.supervisor.Supervisor.hold`, the supervisor's operator hold: from
  approach / align / drill / dwell it holds at once (relative to the patient where tracking
  allows) and neither resumes, retracts nor faults on a timer while it lasts (the force check
  still retracts a bur in bone).  Refused in other states (nothing to hold; use e-stop);
* **estop**: :meth:`~robot.supervisor.Supervisor.fault` with ``operator e-stop``: the
  terminal stop, the arm braked within its acceleration limits;
* **abort**: :meth:`~robot.supervisor.Supervisor.abort`: from approach / align / drill /
  dwell or any hold (a latched monitor's, the operator's) a retract straight out along the
  drill's axis to the standoff (frozen in ``base`` while tracking is untrusted: the arm's own
  kinematics, no camera needed); refused in other states (nothing to abort);
* **ack**: releases an operator hold (:meth:`~robot.supervisor.Supervisor.release`: the
  supervisor resumes once tracking has been fresh for its resume time), resets a fault to idle, or after an aborted run retries
  (:meth:`~robot.loop.DrillLoop.acknowledge_retry`, refused while tracking is stale);
* **start**: from idle, the procedure again (:meth:`~robot.loop.DrillLoop.restart`).

The procedure starts on its own once prepared, as the closed-loop trial does.  No truth is
recorded (a station runs for hours): each tick is the trial's
:meth:`robot.sim.closed_loop.ClosedLoopTrial.control_tick` (the drilling load of an error
model, the loop, the depth stop's margin from the served depth's σ).
"""

from __future__ import annotations

import threading

import numpy as np
import pinocchio as pin

from navigation.guidance.chain import TransformChain
from navigation.guidance.guide import Guide
from navigation.markers.pose import MarkerPose
from navigation.station.control import CommandResult, RobotControl, RobotStatus, check_command
from navigation.tracking.pose_source import PoseFrame
from planning.errors import ProcedureOrderError
from planning.se3 import invert
from robot.sim.closed_loop import ClosedLoopTrial
from robot.sim.scene import SceneConfig
from robot.sim.trial_config import TrialConfig
from robot.supervisor import ACTIVE, State

ESTOP_TEXT = "operator e-stop"
#: The abort's cause as the supervisor reports it.
ABORT_TEXT = "operator abort (station)"


class RobotStationSource(RobotControl):
    """The simulated robot behind the station (module docstring).

    Args:
        rate: camera rate [Hz]: the scene's camera and the station's frames.
        seed: the trial's seed.
    """

    def __init__(self, rate: float = 48.0, seed: int = 0) -> None:
        cfg = TrialConfig(seed=seed, scene=SceneConfig(fps=float(rate)), budget=False)
        self.trial = ClosedLoopTrial(cfg)
        try:
            self.session = s = self.trial.prepare()
        except BaseException:
            self.trial.close()
            raise
        self.world = self.trial.scene.world
        self.ticks = max(1, round(1.0 / (rate * self.world.dt)))
        self.lock = threading.Lock()
        self.index = 0
        self.tool_role, self.patient_role = s.tracked.tool_role, s.tracked.patient_role
        self.roles = {"tool": self.tool_role, "patient": self.patient_role}
        imp = self.trial.implant
        self.chain = TransformChain(imp.T_ct_path, s.registration.T_ct_patient, self._tool_tip())
        self.guide = Guide(
            self.chain, float(imp.drill_depth), max_age=s.supervisor.config.stale_time
        )
        self._closed = False

    def _tool_tip(self) -> np.ndarray:
        """``T_tool_tip``: the calibrated drill tip, else the hand-eye tool marker → the
        nominal model's tip (``T_flange_tool⁻¹ · T_flange_tip``)."""
        s = self.session
        if s.tip is not None:
            return np.asarray(s.tip.T_tool_tip, dtype=float)
        m = self.trial.model
        data = m.model.createData()
        pin.framesForwardKinematics(m.model, data, s.loop.backend.read_joints().q)
        T_bf = np.array(data.oMf[m.frame_id("flange")].homogeneous)
        T_bt = np.array(data.oMf[m.frame_id("tip")].homogeneous)
        return invert(s.handeye.T_flange_tool) @ invert(T_bf) @ T_bt

    # --- the frame feed ---------------------------------------------------------------------

    def _tick(self) -> None:
        self.trial.control_tick()  # the load, the loop, the depth margin (no truth records)

    def read(self) -> PoseFrame | None:
        """One camera period of the robot, and the tracker's latest poses at its clock."""
        if self._closed:
            return None
        for _ in range(self.ticks):
            with self.lock:
                self._tick()
        tracked = self.session.tracked
        t = float(self.world.t)
        last = getattr(tracked, "last_frame", None)
        poses: dict[str, MarkerPose] = {}
        for role in (self.tool_role, self.patient_role):
            mp = None if last is None else last.poses.get(role)
            poses[role] = mp if mp is not None else MarkerPose.missing(role, t)
        state = self.session.supervisor.state.value
        pf = PoseFrame(
            t, poses, self.index, None, {"step": f"navigation (simulated robot): {state}"}
        )
        self.index += 1
        return pf

    def close(self) -> None:
        """Close the PyBullet scene (idempotent)."""
        if not self._closed:
            self._closed = True
            with self.lock:
                self.trial.close()

    # --- the controls -----------------------------------------------------------------------

    def _ack_action(self) -> str | None:
        sup = self.session.supervisor
        if sup.operator_hold:
            return "release hold"
        if sup.state is State.FAULT:
            return "reset fault"
        if sup.state is State.DONE and sup.abort_reason is not None:
            return "retry"
        if sup.state is State.DONE:
            return "reset"
        return None

    def _status(self) -> RobotStatus:
        sup = self.session.supervisor
        cause = None
        if sup.state is State.HOLD:
            cause = sup.hold_cause
        elif sup.state in (State.FAULT, State.RETRACT, State.DONE):
            cause = sup.abort_cause
        return RobotStatus(sup.state.value, cause, sup.operator_hold, float(self.world.t),
                           self._ack_action())  # fmt: skip

    def status(self) -> RobotStatus:
        with self.lock:
            return self._status()

    def command(self, name: str) -> CommandResult:
        name = check_command(name)
        with self.lock:
            ok, msg = self._apply(name)
            return CommandResult(name, ok, msg, self._status())

    def _apply(self, name: str) -> tuple[bool, str]:
        s, t = self.session, float(self.world.t)
        sup, loop = s.supervisor, s.loop
        if name == "estop":
            sup.fault(t, ESTOP_TEXT)
            return True, "e-stop: the supervisor is in fault (arm stopped)"
        if name == "abort":
            if sup.state not in ACTIVE and sup.state is not State.HOLD:
                return False, f"nothing to abort in state {sup.state.value}"
            sup.abort(t, ABORT_TEXT)
            return True, "abort: retracting along the drill's axis to the standoff"
        if name == "hold":
            if sup.state not in ACTIVE and sup.state is not State.HOLD:
                return False, f"nothing to hold in state {sup.state.value} (use e-stop)"
            sup.hold(t)
            return True, "operator hold engaged (the arm stops at the next tick)"
        if name == "start":
            if sup.state is not State.IDLE:
                return False, f"start needs state idle, not {sup.state.value}"
            try:
                loop.restart(t)
            except ProcedureOrderError as exc:  # the bur in bone: abort first
                return False, f"start refused: {exc}"
            return True, "procedure started"
        action = self._ack_action()  # ack
        if action == "release hold":
            sup.release(t)
            return True, "hold released (resumes once tracking is fresh)"
        if action in ("reset fault", "reset"):
            sup.reset(t)
            return True, f"{action}: the supervisor is idle (press start)"
        if action == "retry":
            if loop.acknowledge_retry(t):
                return True, "retry acknowledged: the procedure restarts"
            return False, "retry refused: tracking is stale or the bur is in bone"
        return False, f"nothing to acknowledge in state {sup.state.value}"


__all__ = ["ABORT_TEXT", "ESTOP_TEXT", "RobotStationSource"]
