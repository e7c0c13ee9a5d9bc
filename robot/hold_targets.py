"""The QP's targets while holding, and the lateral admittance's offset on every target.

The drilling loop (:class:`robot.loop.DrillLoop`) sets the QP's target by state; this module
adds what holds and the admittance need on top of that target, each tick:

* **a hold relative to the patient** (:meth:`HoldTargets.follow`): tracking fresh, the monitors
  and the solver ok, not a joint-limit or singularity hold — the target is the tip's pose at
  the hold's onset, fixed in the path frame and moving with the patient's estimated motion, at
  rest on it; otherwise (until the conditions return, when it is anchored afresh at the tip)
  the hold is in base;
* **a hold in base with the bur in bone and an admittance** (:meth:`HoldTargets.hold_base`):
  the QP holds the tip's pose at the hold's onset in base (acceleration-limited as any QP
  motion), so that the admittance's offset can still move the bur with the wall; otherwise the
  hold is the plain stop (:func:`robot.safe_motion.stop_velocity`);
* **the anchor** (:meth:`HoldTargets.anchor`): holds and retracts are anchored at the tip less
  the admittance's offset, which :meth:`HoldTargets.apply_offset` adds back to every target;
* **the offset on the target** (:meth:`HoldTargets.apply_offset`): the admittance's offset and
  velocity (feed-forward) added to the target this tick's branch set, after the target's own
  lateral motion under the tip since the last tick is taken off the offset
  (:meth:`robot.lateral_admittance.LateralAdmittance.consume`: a motion the tracker shows as
  well is followed once — and fed forward once: the target's velocity along the offset it
  consumed is left out of the feed-forward, the admittance's own velocity carries it); the
  lateral task's rate limit is raised by the admittance's speed.  (Before, the last tick's
  target was kept as the array the offset was then added to, so each tick's motion came out as
  minus the offset and nothing was ever consumed: the offset ran to its 3 mm bound and the bur
  followed the tracked jaw on top of it — the fault campaign's jerks 18 of seed 0 and 10 of
  seed 1 at 30 trials, 0.55 mm sideways, now 0.30 and 0.23 mm.)

Units: m, s.
"""

from __future__ import annotations

import numpy as np

from planning.se3 import Array
from robot.lateral_admittance import LateralAdmittance
from robot.model import RobotModel
from robot.safe_motion import PatientHold
from robot.supervisor import Cause, Reason, State
from robot.target import PathTarget
from robot.tasks.lateral import LateralTask

#: A change of the QP's target under the tip larger than this in one tick [m] is a
#: re-anchoring (a new hold, a state's new reference), not a motion the admittance's offset
#: is consumed by.  The tracked axis moves in one step per camera frame: a jaw at a jerk's
#: 80 mm/s peak (issue 14) steps it 1.67 mm at the error model's 48 FPS (1.33 mm at 60 Hz),
#: so 2 mm (1.2× the 48 FPS step).  It was 0.5 mm:
#: a fast jerk's tracked steps were never taken off the offset.
CONSUME_JUMP = 2e-3
_V0 = (0.0, 0.0, 0.0)
#: Holds that must stop, never move: the arm at a joint limit or near a singularity.
_STOPPING = (Cause.JOINT_LIMIT, Cause.SINGULARITY)


def _may_move(reason: Reason | None) -> bool:
    return reason is None or reason.cause not in _STOPPING


class HoldTargets:
    """The hold targets and the admittance's offset of one loop (module docstring).

    ``target``: the QP's target; ``model``: the loop's model (its per-tick state);
    ``lateral``: the QP's lateral task (its rate limit follows the admittance), or ``None``.
    """

    def __init__(
        self,
        target: PathTarget,
        model: RobotModel,
        admittance: LateralAdmittance | None = None,
        lateral: LateralTask | None = None,
    ) -> None:
        self.target, self.model, self.admittance = target, model, admittance
        self.patient_hold = PatientHold()  # a hold relative to the patient
        self.base_hold = PatientHold()  # a hold in base that the admittance may move
        self._base = PathTarget()  # base itself (at rest): the frame of that hold
        self._lateral = lateral
        self._lateral_rate = None if lateral is None else lateral.max_rate
        self._T_ref_prev: Array | None = None  # the last tick's target before the offset
        self._state: State | None = None
        self.follow_ticks = 0  # hold ticks spent following the patient

    def reset(self) -> None:
        """A new attempt: both holds released, the admittance at rest."""
        self.patient_hold.release()
        self.base_hold.release()
        self._T_ref_prev = None
        if self.admittance is not None:
            self.admittance.reset()

    def anchor(self) -> Array:
        """The tip's pose less the admittance's offset (4×4, base)."""
        T = self.model.T_base_tip
        adm = self.admittance
        if adm is None or not adm.active:
            return T
        T = np.array(T, dtype=float)
        T[:3, 3] -= adm.offset
        return T

    def _hold(
        self, hold: PatientHold, frame: PathTarget, velocity: bool, depth: float | None
    ) -> None:
        ht = hold.follow(frame, self.anchor())
        v, w = (ht.v_f, ht.w_f) if velocity else (_V0, _V0)
        self.target.set(
            ht.T_base_path, velocity=v, angular_velocity=w, validate=False,
            depth_ref=0.0, depth_rate=0.0, depth_estimate=depth,
        )  # fmt: skip

    def follow(
        self,
        state: State,
        fresh: bool,
        solver_ok: bool,
        reason: Reason | None,
        axis: PathTarget,
        depth: float | None = None,
    ) -> bool:
        """A hold relative to the patient on ``axis`` (module docstring); ``False``: not
        now (the hold is in base).  ``depth`` [m]: the tip's depth on the planned axis, for
        the hard depth stop (held on the plan, not on the hold's own frame)."""
        if not (state is State.HOLD and fresh and solver_ok and _may_move(reason)):
            self.patient_hold.release()
            return False
        self._hold(self.patient_hold, axis, True, depth)
        return True

    def hold_base(
        self,
        state: State,
        follow: bool,
        in_bone: bool,
        reason: Reason | None,
        depth: float | None = None,
    ) -> bool:
        """A hold in base that the admittance may move (module docstring); ``False``: the
        plain stop.  ``depth`` as for :meth:`follow`."""
        ok = self.admittance is not None and state is State.HOLD and not follow and in_bone
        if not (ok and _may_move(reason)):
            self.base_hold.release()
            return False
        self._hold(self.base_hold, self._base, False, depth)
        return True

    def apply_offset(self, state: State) -> None:
        """Add the admittance's offset and velocity to the target (module docstring)."""
        adm = self.admittance
        if adm is None:
            return
        tg = self.target
        T = np.array(tg.T_base_path, dtype=float)
        prev = self._T_ref_prev
        z = T[:3, 2]
        u = None  # the offset's direction while the target's motion is taken off it
        if prev is not None and state is self._state and adm.active:
            p = self.model.p_tip - adm.offset
            d = T[:3, :3] @ (prev[:3, :3].T @ (p - prev[:3, 3])) + T[:3, 3] - p
            d = d - (d @ z) * z
            n = float(np.linalg.norm(adm.offset))
            if float(np.linalg.norm(d)) < CONSUME_JUMP and n > 0.0:  # a motion, not a jump
                u = adm.offset / n
                if adm.consume(d) <= 0.0:
                    u = None
        self._T_ref_prev, self._state = T.copy(), state  # before the offset is added
        lat = self._lateral
        if lat is not None and self._lateral_rate is not None:
            lat.max_rate = self._lateral_rate + float(np.linalg.norm(adm.velocity))
        if not adm.active:
            return
        off = adm.offset - (adm.offset @ z) * z
        T[:3, 3] += off
        v_t = np.asarray(tg.v_f, dtype=float)
        if u is not None:  # the target's velocity the offset gave up: not fed forward twice
            v_t = v_t - max(float(v_t @ u), 0.0) * u
        v = v_t + adm.velocity
        tg.set(T, velocity=v, depth_estimate=tg.depth_estimate, validate=False)


__all__ = ["CONSUME_JUMP", "HoldTargets"]
