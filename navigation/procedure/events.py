"""The operator's vocabulary: typed events that drive the procedure (paper IV).

A :class:`~navigation.procedure.session.ProcedureSession` consumes two kinds of input: the
events below, from whoever operates (a person at the command line, an API call, or the
simulated operator of :mod:`navigation.sim.operator`), and tracking results (frames) from
any pose or frame source.  Each event names what it is about, so the session can check it
against the case's step graph:

==============================  ===============================================================
event                           effect
==============================  ===============================================================
:class:`InstallPatientMarker`   completes step 1 (the patient marker is on the stent)
:class:`EnterPatient`           completes step 2 (patient information)
:class:`RecogniseMarker`        starts watching one marker (steps 3–5); the frames that follow
                                complete the step once it is ok in ``k`` frames in a row
:class:`StartPivot`             starts capturing pivot poses of an instrument (steps 6–7):
                                every ok pose of the frames that follow is captured
:class:`FinishPivot`            calibrates from the captured poses (eq. 3): completes step 6,
                                or, for the handpiece, waits for the sleeve spin; a refused or
                                *poor* attempt asks for another pivot
:class:`StartSpin`              starts capturing the handpiece spun in its sleeve (step 7)
:class:`FinishSpin`             fits the drill axis: completes step 7
:class:`CapturePLM`             the digitizer pedal on a stent bead: the frames that follow
                                are averaged over a still window (eq. 2), steps 8..
:class:`AcceptRegistration`     fits the paired-point registration and completes the last step
                                when its FRE passes the gate; otherwise asks to re-digitize the
                                worst fiducial
:class:`Cancel`                 abandons the activity in progress; its step stays pending
==============================  ===============================================================

The session answers every input with a :class:`Progress`: the step it completed (if any),
what it waits for next, and a refusal with the step to redo.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any, NamedTuple

from planning.patient import PatientInfo
from planning.procedure import StepSpec


class Role(str, enum.Enum):
    """What a tracked marker is on: the patient's stent, the digitizer or the handpiece."""

    PATIENT = "patient"
    DIGITIZER = "digitizer"
    TOOL = "tool"


@dataclass(frozen=True)
class InstallPatientMarker:
    """Step 1: the patient marker is clamped on the stent (``mount`` describes where)."""

    mount: str = "stent clamp"


@dataclass(frozen=True)
class EnterPatient:
    """Step 2: the patient information."""

    patient: PatientInfo


@dataclass(frozen=True)
class RecogniseMarker:
    """Steps 3–5: the marker of ``role`` is brought into view; watch it."""

    role: Role


@dataclass(frozen=True)
class StartPivot:
    """Steps 6–7: the instrument of ``role`` pivots in a divot; capture its poses.

    ``target_spread`` [rad]: the spread the operator aims at, when known (kept in the
    attempt's record).
    """

    role: Role
    target_spread: float | None = None


@dataclass(frozen=True)
class FinishPivot:
    """Steps 6–7: pivoting done; calibrate the tip from the captured poses."""


@dataclass(frozen=True)
class StartSpin:
    """Step 7: the handpiece's bit in the calibration sleeve; capture the spin."""


@dataclass(frozen=True)
class FinishSpin:
    """Step 7: spin done; fit the drill axis."""


@dataclass(frozen=True)
class CapturePLM:
    """Steps 8..: the digitizer tip rests on the bead ``name`` (the plan's fiducial name,
    or ``PLM<i>``); average the frames that follow."""

    name: str


@dataclass(frozen=True)
class AcceptRegistration:
    """The last step: fit the paired-point registration and keep it if the FRE is good."""


@dataclass(frozen=True)
class Cancel:
    """Abandon the activity in progress (a pivot, a recognition, a capture): its step stays
    pending, and any step may be started next."""


Event = (
    Cancel
    | InstallPatientMarker
    | EnterPatient
    | RecogniseMarker
    | StartPivot
    | FinishPivot
    | StartSpin
    | FinishSpin
    | CapturePLM
    | AcceptRegistration
)


class Progress(NamedTuple):
    """The session's answer to one input.

    done: the step completed by this input (``None`` if none); result: its saved result.
    waiting: what the session waits for now, in words (e.g. ``"frames of marker T"``).
    refused: why an attempt was refused (a poor pivot, a registration over the FRE gate),
    else ``None``; redo: the step to redo before trying again (the worst fiducial).
    """

    done: StepSpec | None = None
    result: dict[str, Any] | None = None
    waiting: str = "an event"
    refused: str | None = None
    redo: str | None = None


__all__ = [
    "AcceptRegistration",
    "Cancel",
    "CapturePLM",
    "EnterPatient",
    "Event",
    "FinishPivot",
    "FinishSpin",
    "InstallPatientMarker",
    "Progress",
    "RecogniseMarker",
    "Role",
    "StartPivot",
    "StartSpin",
]
