"""The tracked drill in the loop: the optical tip is what the controller serves.

The controller drives the tip of its kinematic model (:class:`~robot.model.RobotModel`, with
the calibrated drill tip) onto the tracked axis.  That tip is wrong by the arm's kinematic
error (joint offsets, link lengths), by the hand-eye error and by any deflection under load;
the camera sees the real handpiece.  :class:`FusedAxis` wraps the
:class:`~robot.tracked_axis.TrackedAxis` and, per camera frame with the tool marker tracked,
compares the two tips at the frame's exposure joints:

* optical: ``T_base_tip,opt = T_base_cam · T_cam_tool · T_tool_tip`` (the online camera
  estimate, the tracked tool pose, the calibrated tip);
* kinematic: ``T_base_tip,kin = FK(q_k)`` of the controller's model;

the correction ``Δ`` (a translation ``c = p_opt − p_kin`` and a rotation ``R_c = R_opt·R_kinᵀ``
about the kinematic tip) is low-pass filtered with time constant ``tau`` (model error and
deflection vary slowly; the optical tip's noise does not), and the axis the controller is given
is ``Δ⁻¹ · T_base_path``: the controller then puts the *corrected* tip ``Δ · T_kin`` — the
optical tip, filtered — on the planned axis.  Both tips and the axis go through the same
``T_base_cam``, so its error cancels (paper eq. 1 is relative).

The correction is **frozen while the tip is in bone** (``freeze_in_bone``: its depth along the
axis past ``freeze_depth``): there the optical-vs-kinematic difference is mostly the arm's
deflection under the drilling thrust, which springs back when the feed stops — serving it would
drive the tip on by the deflection and overshoot the depth stop when the load is released (the
campaign measured 5–7 of 10 trials over the stop, against none with the frozen correction).
So the correction is the slowly varying model and hand-eye error measured up to the entry.
For the same reason the tracked axis's online camera estimate is held in bone
(``hold_camera_in_bone``, :attr:`robot.tracked_axis.TrackedAxis.camera_hold`): it is the mean of
``T_base_flange(q) · T_flange_tool · T_cam_tool⁻¹`` over the tool frames, and a handpiece pushed
back by the thrust moves that mean, and with it the planned axis, by the deflection times the
loaded frames' share — an axis moved deeper than it is drives the bur on past the stop (the
campaign measured served depths drifting 0.2 mm shallow over a hole before the hold).

The kinematic tip is kept as an independent cross-check (:class:`TipCrossCheck`, the raw
per-frame discrepancy, for a safety monitor).  A raw discrepancy above ``max_discrepancy`` is
not folded in (an outlier or a lost marker pose).  The filter's step is the time since the
last folded frame, clamped to one frame period of the feed: after a freeze or a gap it goes on
as from the frame before, never restarting on one raw frame.  Units: m, rad, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from planning.errors import InputError
from planning.se3 import Array, from_rotvec, make_transform, validate_transform
from robot.loop import AxisEstimate, AxisSource
from robot.model import RobotModel
from robot.pose_feed import usable
from robot.tracked_axis import TrackedAxis

#: ``FusionConfig.freeze_depth`` is a depth along the axis [m]: within a dental implant's
#: length (≤ 18 mm) of the entry.
MAX_FREEZE_DEPTH = 0.02


#: Cross-checks kept in :attr:`FusedAxis.history` (at least; 7 min at 48 FPS).
HISTORY = 20000


@dataclass(frozen=True)
class FusionConfig:
    """``tau`` [s]: time constant of the correction's filter; ``fuse_rotation``: correct the
    drill axis's direction too (else the position only); ``max_discrepancy`` [m]: larger raw
    discrepancies are not folded in; ``enabled``: False serves the kinematic tip (the
    correction is still estimated and reported); ``freeze_in_bone`` / ``freeze_depth`` [m]:
    hold the correction while the tip is past that depth along the axis (module docstring);
    ``hold_camera_in_bone``: hold the tracked axis's online camera estimate then too."""

    tau: float = 0.5
    fuse_rotation: bool = True
    max_discrepancy: float = 5e-3
    enabled: bool = True
    freeze_in_bone: bool = True
    freeze_depth: float = 0.0
    hold_camera_in_bone: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tau) and self.tau > 0.0):
            raise InputError(field="FusionConfig.tau", value=self.tau, expected="> 0 s")
        if not (math.isfinite(self.max_discrepancy) and self.max_discrepancy > 0.0):
            raise InputError(
                field="FusionConfig.max_discrepancy", value=self.max_discrepancy,
                expected="> 0 m",
            )  # fmt: skip
        # a NaN depth never compares past it: the correction would never freeze in bone
        if not (math.isfinite(self.freeze_depth) and abs(self.freeze_depth) <= MAX_FREEZE_DEPTH):
            raise InputError(
                field="FusionConfig.freeze_depth", value=self.freeze_depth,
                expected=f"finite, within ±{MAX_FREEZE_DEPTH * 1e3:g} mm [m]",
            )  # fmt: skip


class TipCrossCheck(NamedTuple):
    """One frame's comparison: exposure ``t`` [s], the optical and kinematic tips in ``base``
    [m], their raw distance [m], the filtered correction's translation [m] and angle [rad],
    and whether the frame was folded in."""

    t: float
    p_optical: Array
    p_kinematic: Array
    discrepancy: float
    correction: Array
    correction_angle: float
    used: bool


class FusedAxis(AxisSource):
    """The tracked axis, corrected so that the optical tip is served (module docstring).

    Args:
        tracked: the tracked axis (its frames, its online camera estimate).
        model: the controller's model (its Pinocchio model; a private data is used).
        T_tool_tip: the calibrated tip in the tool-marker frame (4×4, m).
        config: the filter's settings.
    """

    def __init__(
        self,
        tracked: TrackedAxis,
        model: RobotModel,
        T_tool_tip: Array,
        config: FusionConfig | None = None,
    ) -> None:
        self.tracked, self.model = tracked, model
        self.T_tool_tip = validate_transform(T_tool_tip, "T_tool_tip")
        self.config = config or FusionConfig()
        self._data = model.model.createData()
        self._tip = model.frame_id(model.tip_frame)
        self._frames = tracked.frames
        self._t_last = -math.inf
        self.c = np.zeros(3)  # filtered translation [m]
        self.r = np.zeros(3)  # filtered rotation vector [rad]
        self.p_ref = np.zeros(3)  # the kinematic tip the rotation is about
        self.initialized = False
        self.cross_check: TipCrossCheck | None = None
        self.frozen = False  # the tip in bone: the correction held
        #: the frames' cross-checks, the last :data:`HISTORY` to ``2·HISTORY`` of them
        self.history: list[TipCrossCheck] = []
        self.history_offset = 0  # cross-checks dropped from the front of ``history``

    def _kinematic(self, q: Array) -> Array:
        pin.framesForwardKinematics(self.model.model, self._data, q)
        return np.array(self._data.oMf[self._tip].homogeneous)

    def _fold(self) -> None:
        fr = self.tracked.last_frame
        if fr is None:
            return
        tool = fr.poses.get(self.tracked.tool_role)
        if not usable(tool):
            return
        T_opt = self.tracked.T_base_cam @ tool.T_cam_marker @ self.T_tool_tip
        T_kin = self._kinematic(fr.q)
        c = T_opt[:3, 3] - T_kin[:3, 3]
        r = np.asarray(pin.log3(T_opt[:3, :3] @ T_kin[:3, :3].T))
        d = float(np.linalg.norm(c))
        used = d <= self.config.max_discrepancy and not self.frozen
        if used:
            if not self.initialized:
                self.c, self.r, self.initialized = c, r, True
            else:
                # the time since the last folded frame, at most one frame period: after a
                # freeze in bone or a gap the filter goes on from where it was, it does not
                # restart on one raw (noisy) frame
                dt = min(max(fr.timestamp - self._t_last, 0.0), self.tracked.feed.period)
                a = 1.0 - math.exp(-dt / self.config.tau)
                self.c = self.c + a * (c - self.c)
                self.r = self.r + a * (r - self.r)
            self.p_ref = T_kin[:3, 3]
            self._t_last = fr.timestamp
        self.cross_check = TipCrossCheck(
            fr.timestamp, T_opt[:3, 3], T_kin[:3, 3], d, self.c.copy(),
            float(np.linalg.norm(self.r)), used,
        )  # fmt: skip
        self.history.append(self.cross_check)
        if len(self.history) > 2 * HISTORY:  # a station runs for hours: keep the last ones
            drop = len(self.history) - HISTORY
            del self.history[:drop]
            self.history_offset += drop

    def correction(self) -> Array:
        """``Δ`` (4×4): the kinematic tip → the optical tip, filtered (identity before any
        frame)."""
        if not self.initialized:
            return np.eye(4)
        R = from_rotvec(self.r)[:3, :3] if self.config.fuse_rotation else np.eye(3)
        return make_transform(R, self.p_ref + self.c - R @ self.p_ref)

    def estimate(self, t: float, q: Array) -> AxisEstimate:
        """The tracked axis with ``Δ⁻¹`` applied (module docstring)."""
        est = self.tracked.estimate(t, q)
        cfg = self.config
        if cfg.freeze_in_bone and est.patient_age < math.inf:
            T = est.T_base_path
            depth = float(T[:3, 2] @ (self.model.p_tip - T[:3, 3]))
            self.frozen = self.initialized and depth > cfg.freeze_depth
            if cfg.hold_camera_in_bone:
                self.tracked.camera_hold = self.frozen
        if self.tracked.frames != self._frames:
            self._frames = self.tracked.frames
            self._fold()
        if not (self.config.enabled and self.initialized) or not est.patient_age < math.inf:
            return est
        D = self.correction()
        R, p = D[:3, :3], D[:3, 3]
        T = est.T_base_path
        T_served = make_transform(R.T @ T[:3, :3], R.T @ (T[:3, 3] - p))
        return est._replace(T_base_path=T_served)

    def summary(self) -> dict[str, float]:
        """The cross-check over the frames kept: mean / max raw discrepancy [mm], the final
        correction [mm, deg], frames compared."""
        d = [h.discrepancy for h in self.history]
        return {
            "discrepancy_mm_mean": float(np.mean(d) * 1e3) if d else math.nan,
            "discrepancy_mm_max": float(np.max(d) * 1e3) if d else math.nan,
            "correction_mm": float(np.linalg.norm(self.c) * 1e3),
            "correction_deg": math.degrees(float(np.linalg.norm(self.r))),
            "frames": len(d),
        }


__all__ = ["MAX_FREEZE_DEPTH", "FusedAxis", "FusionConfig", "TipCrossCheck"]
