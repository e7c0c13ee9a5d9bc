"""How the simulated operator performs the procedure and how strict its steps are
(:class:`RunnerConfig`, used by :class:`navigation.procedure.runner.ProcedureRunner`).

The defaults are a careful operator at the camera's 48 Hz: about 2.5 s of pivoting per
instrument (≥ 30° spread, refused below 20° or on a *poor* verdict and redone wider), a
1.25 s sleeve spin for the drill axis, one second of still digitizer per fiducial.  The
digitization window is long because, with 0.1 px centroid noise, per-frame points in the
patient-marker frame scatter by 2–3 mm RMS (the L marker's rotation about its long stroke
rests on one LED 20 mm away, and the stent beads lie ~0.1 m from it): the window mean is
what counts, and ``digitize_max_motion`` only catches a tip that slid off its bead.
:meth:`RunnerConfig.quick` is about half the frames, for tests and ``dentnav demo --quick``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from navigation.sim.motions import Tremor
from planning.errors import InputError


@dataclass(frozen=True)
class RunnerConfig:
    """How the simulated operator works and how strict the steps are.

    fps: camera rate [Hz]; stray: stray reflections per image.
    recognise_consecutive: frames in a row the marker must be ok to count as recognised;
    recognise_max_frames: give up after that many frames.
    pivot_duration [s], pivot_spreads [rad]: the pivot motion of attempt 1, 2, … (a refused
    or poor calibration is retried with the next spread); pivot_slip [m]: the tip leaves
    the divot by this much during the first attempt (0: no fault); pivot_min_spread [rad];
    pivot_method: ``robust``, ``algebraic`` or ``sphere``.
    spin_duration [s], spin_angle [rad]: the sleeve spin of the handpiece (drill axis).
    digitize_window [frames], digitize_settle [s] (approach before the pedal),
    digitize_max_frames, digitize_max_motion [m]; fle [m]: RMS localisation error of the
    digitizer tip on a bead; max_fre [m]: a registration above it re-digitizes the worst PLM.
    tremor: hand tremor while holding an instrument.  seed: operator randomness.
    """

    fps: float = 48.0
    stray: int = 2
    recognise_consecutive: int = 5
    recognise_max_frames: int = 144
    pivot_duration: float = 2.5
    pivot_spreads: tuple[float, ...] = (math.radians(32.0), math.radians(38.0), math.radians(44.0))
    pivot_slip: float = 0.0
    pivot_min_spread: float = math.radians(20.0)
    pivot_method: str = "robust"
    spin_duration: float = 1.25
    spin_angle: float = math.radians(40.0)
    digitize_window: int = 48
    digitize_settle: float = 0.3
    digitize_max_frames: int = 192
    digitize_max_motion: float = 10.0e-3
    fle: float = 0.15e-3
    max_fre: float = 1.0e-3
    tremor: Tremor = field(default_factory=Tremor)
    seed: int = 0

    def __post_init__(self) -> None:
        from navigation.calibration.pivot import METHODS

        def need(ok: bool, name: str, expected: str) -> None:
            if not ok:
                raise InputError(field=f"RunnerConfig.{name}", value=getattr(self, name),
                                 expected=expected)  # fmt: skip

        need(math.isfinite(self.fps) and 10.0 <= self.fps <= 500.0, "fps", "10–500 Hz")
        need(isinstance(self.stray, int) and 0 <= self.stray <= 50, "stray", "an integer 0–50")
        for name in ("recognise_consecutive", "recognise_max_frames", "digitize_max_frames"):
            need(isinstance(getattr(self, name), int) and getattr(self, name) >= 1, name, "≥ 1")
        need(isinstance(self.digitize_window, int) and self.digitize_window >= 2,
             "digitize_window", "≥ 2 frames")  # fmt: skip
        need(len(self.pivot_spreads) >= 1 and all(0 < a < math.radians(60) for a in
             self.pivot_spreads), "pivot_spreads", "1 or more spreads in (0, 60°) [rad]")  # fmt: skip
        need(self.pivot_method in METHODS, "pivot_method", " | ".join(METHODS))
        for name in ("pivot_duration", "spin_duration", "digitize_max_motion", "max_fre"):
            need(math.isfinite(getattr(self, name)) and getattr(self, name) > 0, name, "> 0")
        for name in ("pivot_slip", "digitize_settle", "fle", "pivot_min_spread", "spin_angle"):
            need(math.isfinite(getattr(self, name)) and getattr(self, name) >= 0, name, "≥ 0")

    @classmethod
    def quick(cls, **changes: Any) -> RunnerConfig:
        """Shorter motions for tests and the ``--quick`` demo (about half the frames)."""
        base = dict(
            recognise_consecutive=3, pivot_duration=1.25, spin_duration=0.6,
            digitize_window=24, digitize_settle=0.15,
        )  # fmt: skip
        return cls(**{**base, **changes})


__all__ = ["RunnerConfig"]
