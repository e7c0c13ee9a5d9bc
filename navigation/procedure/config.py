"""How strict the procedure's steps are (:class:`ProcedureConfig`, used by
:class:`navigation.procedure.session.ProcedureSession`).

The defaults suit a tracker at about 48 Hz: a marker counts as recognised when it is ok in
5 frames in a row (within 144 frames); a tip calibration needs ≥ 20° of spread and a verdict
better than *poor*, with 3 attempts; a digitized point is the mean over a still window of
48 frames (one second).  The window is long because, with 0.1 px centroid noise, per-frame
points in the patient-marker frame scatter by 2–3 mm RMS (the L marker's rotation about its
long stroke rests on one LED 20 mm away, and the stent beads lie ~0.1 m from it): the window
mean is what counts, and ``digitize_max_motion`` only catches a tip that slid off its bead.
A registration over ``max_fre`` is refused and the worst fiducial re-digitized once.
:meth:`ProcedureConfig.quick` is the shorter windows of the tests and ``dentnav demo --quick``.

How the *simulated* operator moves is its own configuration
(:class:`navigation.sim.operator.OperatorConfig`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from planning.errors import InputError


@dataclass(frozen=True)
class ProcedureConfig:
    """How strict the steps are.

    Attributes:
        recognise_consecutive: frames in a row the marker must be ok to count as recognised.
        recognise_max_frames: give up recognising after that many frames.
        pivot_method: ``robust``, ``algebraic`` or ``sphere`` (eq. 3 solvers).
        pivot_min_spread: smallest accepted rotation spread of a pivot [rad].
        pivot_max_attempts: refused or poor pivots tolerated before the step fails.
        digitize_window: frames averaged for one digitized point.
        digitize_max_frames: frames after the pedal before digitizing gives up.
        digitize_max_motion: largest accepted digitizer motion in the window [m].
        max_fre: a registration with a larger FRE is refused [m].
        seed: seed of the robust pivot solver's sampling.
        seating_spec: per-axis σ [m] of seating the digitizer on a bead, as its maker states
            it (0.10 mm: the repeatability of a tracked stylus in a conical divot, the order
            NDI states for passive probes).
        ct_fle: 3-D RMS [m] of localising a bead in the CT (0.15 mm: a 0.3 mm voxel's
            uniform quantisation, 0.3·√(3/12), the CBCT voxels of implant planning).
        patient_rotation_spec, patient_translation_spec: per-axis σ [rad], [m] of the tracked
            patient frame's systematic error against a tracked tip, the same for every
            fiducial (one view of the digitizing): the markers' LEDs as built and the stereo
            calibration's warp.  Defaults 0.19° and 0.20 mm: the project's own measurement
            of this tracker (0.05 mm LEDs, its stereo calibration on 10 chessboard pairs) over
            24 seeded worlds (100–123): 0.51 mm RMS at the entry, 79 mm from the marker
            (``python -m navigation.sim.world_frame_bias``).
        stent_reseat_spec, stent_reseat_angle_spec: the stent's stated repeatability of
            seating at surgery against the scan, 3-D RMS [m] and RMS angle [rad] (0.15 mm,
            0.5°: the error model's stated reseating).

    The predicted TRE is Fitzpatrick's with the FLE of this model (seating, each point's
    measured jitter averaged over its window, CT localisation), or the FLE the FRE implies when
    that is larger — with three fiducials the FRE has three degrees of freedom and alone
    underestimates the FLE several-fold — plus the errors all fiducials share, which no fit
    averages (:mod:`navigation.calibration.tre_shared`): the digitizer's tip calibration, the
    patient frame's systematic error and the stent's reseating.
    """

    recognise_consecutive: int = 5
    recognise_max_frames: int = 144
    pivot_method: str = "robust"
    pivot_min_spread: float = math.radians(20.0)
    pivot_max_attempts: int = 3
    digitize_window: int = 48
    digitize_max_frames: int = 192
    digitize_max_motion: float = 10.0e-3
    max_fre: float = 1.0e-3
    seed: int = 0
    seating_spec: float = 0.10e-3
    ct_fle: float = 0.15e-3
    patient_rotation_spec: float = math.radians(0.19)
    patient_translation_spec: float = 0.20e-3
    stent_reseat_spec: float = 0.15e-3
    stent_reseat_angle_spec: float = math.radians(0.5)

    def __post_init__(self) -> None:
        from navigation.calibration.pivot import METHODS

        def need(ok: bool, name: str, expected: str) -> None:
            if not ok:
                raise InputError(field=f"ProcedureConfig.{name}", value=getattr(self, name),
                                 expected=expected)  # fmt: skip

        for name in ("recognise_consecutive", "recognise_max_frames", "digitize_max_frames",
                     "pivot_max_attempts"):  # fmt: skip
            v = getattr(self, name)
            need(isinstance(v, int) and not isinstance(v, bool) and v >= 1, name, "≥ 1")
        need(isinstance(self.digitize_window, int) and self.digitize_window >= 2,
             "digitize_window", "≥ 2 frames")  # fmt: skip
        need(self.pivot_method in METHODS, "pivot_method", " | ".join(METHODS))
        for name in ("digitize_max_motion", "max_fre"):
            need(math.isfinite(getattr(self, name)) and getattr(self, name) > 0, name, "> 0")
        for name in ("seating_spec", "ct_fle", "patient_translation_spec", "stent_reseat_spec"):
            v = getattr(self, name)
            need(math.isfinite(v) and 0 <= v <= 5e-3, name, "0–0.005 m")
        for name in ("patient_rotation_spec", "stent_reseat_angle_spec"):
            v = getattr(self, name)
            need(math.isfinite(v) and 0 <= v <= math.radians(10.0), name, "0–0.175 rad (10°)")
        v = self.pivot_min_spread
        need(math.isfinite(v) and v >= 0, "pivot_min_spread", "≥ 0")

    @classmethod
    def quick(cls, **changes: Any) -> ProcedureConfig:
        """Shorter windows for tests and the ``--quick`` demo."""
        return cls(**{"recognise_consecutive": 3, "digitize_window": 24, **changes})


#: The former name (the procedure's strictness was the simulated runner's config); kept for
#: callers that read its gates, e.g. ``RunnerConfig().max_fre``.
RunnerConfig = ProcedureConfig

__all__ = ["ProcedureConfig", "RunnerConfig"]
