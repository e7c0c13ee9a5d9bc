"""What one closed-loop trial is given and what it returns (:mod:`robot.sim.closed_loop`).

:class:`TrialConfig` — the settings (SI units), with the typed parts a trial needs: the
patient's :class:`~navigation.sim.jaw_motion.Jerk`, the LED
:class:`~navigation.sim.freehand.Occlusion` s and the supervisor's
:class:`~robot.supervisor.SupervisorLimits`; :class:`TrialResult` — the outcome;
:func:`trial_phantom` — the synthetic phantom the trials drill (built once per process).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from navigation.sim.error_model import ErrorModel
from navigation.sim.freehand import Occlusion
from navigation.sim.jaw_motion import Jerk
from navigation.sim.patient_motion import PatientMotion
from planning.errors import InputError
from planning.outcome import HoleDeviation
from planning.phantom import Phantom, PhantomSpec, make_phantom
from planning.plan import Implant
from planning.trajectory import FeedLimits
from robot.depth_margin import DepthMarginConfig
from robot.sim.scene import SceneConfig
from robot.supervisor import SupervisorLimits
from robot.tip_fusion import FusionConfig
from robot.tracked_axis import TrackingConfig

#: Default drilling feed: 2 mm/s into bone, jerk-limited; retract at 10 mm/s.
DEFAULT_FEED = FeedLimits(
    feed_rate=2e-3,
    feed_acceleration=20e-3,
    feed_jerk=200e-3,
    retract_rate=10e-3,
    retract_acceleration=100e-3,
    retract_jerk=1000e-3,
)


@dataclass(frozen=True)
class TrialConfig:
    """Settings of one trial (SI units).

    seed: seeds the camera noise, the seating errors and the start pose.
    implant: the planned implant (default: the phantom plan's); motion: the patient's motion
    (default still).  scene / tracking: camera and estimator settings.  feed: drilling
    limits.  standoff: pre-entry distance above the entry [m]; depth_margin: the depth stop's
    margin below the plan [m].  start_angle [rad] / start_distance [m]: how far the start
    pose is from the pre-entry pose (random direction).  handeye_poses / handeye_frames /
    registration_frames: calibration effort.  jerk: a sudden patient move superposed on the
    motion (its ``t0`` from the start of the drilling loop).  occlusions: LED occlusions
    (times from the start of the drilling loop).  max_time: the loop's time limit [s].
    retries: restarts after a retraction the supervisor marks retryable (a deviation, lost
    tracking), each only once the simulated operator acknowledges it (``operator_ack``;
    refused while tracking is stale).  budget: run the error-budget chains.  supervisor: the
    supervisor's times and tolerances (:class:`~robot.supervisor.SupervisorLimits`, e.g.
    ``dwell_time``).  errors: the error model the scene applies
    (:class:`~navigation.sim.error_model.ErrorModel`: the arm as built, the drill's bur, the
    camera, markers, rig, seating); with it the drill tip is calibrated and verified before the
    registration and the optical tip is served (:mod:`robot.tip_fusion`, ``fusion``).
    ``None``: the exact scene of before.  depth_confidence: with a served-tip predictor (an
    error model), the depth stop's margin is raised while aligning so that the hole passes
    the plan by more than 0.2 mm with at most 1 − this probability
    (:class:`robot.depth_margin.UncertainDepthMargin`, ``depth_margin`` its floor); ``None``:
    the fixed ``depth_margin``.  characterise_markers: before tracking, characterise the tool
    and patient markers' as-built LED geometry from the tracker's own points (the markers
    turned by hand in front of the camera; :class:`~robot.sim.scene.RobotScene`, whose module
    docstring has the details): the tracker, the hand-eye and the served uncertainty then use
    the characterised geometry and the served uncertainty the characterisation's remaining
    LED error instead of the maker's 0.05 mm.  Only with an error model whose
    ``led_position_error_mm`` > 0 (``--errors ideal``: nothing to characterise, the trial as
    before); ``False``: the design, as before the step existed.
    """

    seed: int = 0
    implant: Implant | None = None
    motion: PatientMotion | None = None
    scene: SceneConfig = field(default_factory=SceneConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    feed: FeedLimits = DEFAULT_FEED
    standoff: float = 5e-3
    depth_margin: float = 1e-4
    start_angle: float = math.radians(8.0)
    start_distance: float = 0.03
    handeye_poses: int = 12
    handeye_frames: int = 8
    registration_frames: int = 60
    fiducials: int = 6
    jerk: Jerk | None = None
    occlusions: tuple[Occlusion, ...] = ()
    max_time: float = 30.0
    retries: int = 1
    operator_ack: bool = True
    budget: bool = True
    supervisor: SupervisorLimits = field(default_factory=SupervisorLimits)
    errors: ErrorModel | None = None
    fusion: FusionConfig = field(default_factory=FusionConfig)
    depth_confidence: float | None = 0.99
    characterise_markers: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.characterise_markers, bool):
            raise InputError(
                field="characterise_markers", value=self.characterise_markers,
                expected="True or False",
            )  # fmt: skip
        if not (math.isfinite(self.depth_margin) and 0.0 <= self.depth_margin <= 2e-3):
            raise InputError(field="depth_margin", value=self.depth_margin, expected="0–2 mm [m]")
        if self.depth_confidence is not None:  # checked where it is used, named here
            DepthMarginConfig(base_margin=self.depth_margin, confidence=self.depth_confidence)
        if not (math.isfinite(self.max_time) and self.max_time > 0):
            raise InputError(field="max_time", value=self.max_time, expected="> 0 s")


class TrialResult(NamedTuple):
    """Outcome of one trial.

    deviation: the hole against the plan (None if no hole was drilled); completed: the
    procedure ended in ``done`` at the planned depth; final_state; transitions (t, to, cause);
    handeye / registration: calibration figures; budget: the error budget (mm, deg);
    sim_time [s] of the loop, wall_time [s] of the whole trial, loop_wall_time [s] of the loop;
    realtime_factor of the loop; tick_us_median: the controller's median tick; frames:
    camera frames tracked; faults: loop exceptions caught; retries used; tip: the drill's
    calibration and verification and the optical/kinematic cross-check (mm, deg; ``None``
    without an error model); arm: the arm as built (``None`` without); max_excursion_mm: the
    TRUE tip's largest distance off the planned axis below the bone surface less the drill's
    radius (:mod:`robot.sim.excursion`); guidance: the served
    tip against the TRUE tip over the guidance frames and its 95 % coverage
    (:func:`robot.sim.budget.display_figures`, mm).
    """

    deviation: HoleDeviation | None
    completed: bool
    final_state: str
    transitions: list[tuple[float, str, str]]
    handeye: dict[str, Any]
    registration: dict[str, Any]
    budget: dict[str, float]
    sim_time: float
    wall_time: float
    loop_wall_time: float
    realtime_factor: float
    tick_us_median: float
    frames: int
    faults: list[str]
    retries: int
    tip: dict[str, Any] | None = None
    arm: dict[str, float] | None = None
    max_excursion_mm: float | None = None
    guidance: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the deviation as a dict, the transitions as ``{t, to, cause}``."""
        d = self._asdict()
        d["deviation"] = None if self.deviation is None else self.deviation.to_dict()
        d["transitions"] = [
            {"t": round(t, 4), "to": to, "cause": cause} for t, to, cause in self.transitions
        ]
        return d


@functools.lru_cache(maxsize=4)
def trial_phantom(n_fiducials: int) -> Phantom:
    """The synthetic phantom with ``n_fiducials`` beads on the spread stent (PLM2 and PLM4 on
    its buccal flange: :mod:`planning.phantom`), built once per process: ~1 s."""
    if not (isinstance(n_fiducials, int) and 3 <= n_fiducials <= 6):
        raise InputError(field="fiducials", value=n_fiducials, expected="an integer 3–6")
    return make_phantom(PhantomSpec(n_fiducials=n_fiducials, stent="spread"))


__all__ = ["DEFAULT_FEED", "TrialConfig", "TrialResult", "trial_phantom"]
