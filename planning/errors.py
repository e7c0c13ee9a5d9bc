"""The project's one exception hierarchy.

Every error raised on bad input or a failed operation derives from
:class:`DentnavError`.  Errors about a value carry the offending ``field``, the
``value`` that was given and what was ``expected``, and compose a message that
names all three, e.g.::

    marker 'probe'.leds_mm: got 2 LEDs, expected 3 to 8 LEDs

The CLI prints ``str(error)`` on one line and exits non-zero; no traceback.

Subclasses also derive from the matching builtin (``ValueError``,
``OSError``...) so that generic callers can still catch them idiomatically.
"""

from __future__ import annotations

from typing import Any

import numpy as np

_UNSET: Any = object()


def _short(value: Any, limit: int = 80) -> str:
    """A compact, single-line representation of ``value`` for messages: a long one keeps its
    head and its tail (a path's file name, a list's last items) around ``...``."""
    if isinstance(value, np.ndarray):
        if value.size > 12:
            text = f"array(shape={value.shape}, dtype={value.dtype})"
        else:
            text = np.array2string(value, precision=4, separator=", ").replace("\n", "")
    elif isinstance(value, float):
        text = f"{value:.6g}"
    elif isinstance(value, str):
        text = value
    else:
        text = repr(value)
    text = " ".join(text.split())
    if len(text) <= limit:
        return text
    head = 2 * limit // 3
    return text[:head] + "..." + text[len(text) - (limit - head - 3) :]


class DentnavError(Exception):
    """Base of every dentnav error.

    Parameters
    ----------
    message:
        Free text; when ``field`` is given it is appended as a detail.
    field:
        Name of the input field / parameter / file entry at fault.
    value:
        The value that was given (kept on the instance, shortened in the text).
    expected:
        What would have been accepted.
    """

    def __init__(
        self,
        message: str | None = None,
        *,
        field: str | None = None,
        value: Any = _UNSET,
        expected: str | None = None,
    ) -> None:
        self.field = field
        self.value = None if value is _UNSET else value
        self.expected = expected
        self.detail = message
        parts: list[str] = []
        if field is not None:
            head = f"{field}:"
            if value is not _UNSET:
                head += f" got {_short(value)}"
            if expected is not None:
                head += ("," if value is not _UNSET else "") + f" expected {expected}"
            parts.append(head)
            if message:
                parts.append(f"({message})")
        elif message:
            parts.append(message)
        text = " ".join(parts) if parts else self.__class__.__name__
        super().__init__(text)


# --- values --------------------------------------------------------------------------------


class InputError(DentnavError, ValueError):
    """A value given to the library is malformed, out of range or inconsistent."""


class ShapeError(InputError):
    """An array has the wrong shape, dtype or number of channels."""


class TransformError(InputError):
    """A 4×4 matrix is not a rigid transform (non-orthonormal, NaN, bad last row...)."""


class GeometryError(InputError):
    """Degenerate geometry: collinear points, duplicates, too little spread, rank loss."""


class UnitsError(InputError):
    """A value looks like it was given in the wrong units (e.g. mm where m is expected)."""


# --- files ---------------------------------------------------------------------------------


class FileFormatError(DentnavError, ValueError):
    """A file exists but its content is malformed or misses a required field."""

    def __init__(self, message: str | None = None, *, path: Any = None, **kwargs: Any) -> None:
        self.path = path
        if path is not None:
            message = f"{path}: {message}" if message else str(path)
        super().__init__(message, **kwargs)


class FileAccessError(DentnavError, OSError):
    """A file or directory cannot be read or written (missing, not writable, exists)."""


# --- operations ----------------------------------------------------------------------------


class CalibrationError(DentnavError):
    """A calibration (pivot, stereo, hand-eye) cannot give a trustworthy result."""


class RegistrationError(DentnavError):
    """Paired-point registration cannot give a trustworthy result."""


class TrackingError(DentnavError):
    """The tracker cannot process a frame (bad rig, bad images)."""


class DigitizationError(DentnavError):
    """A digitized point cannot be trusted: a marker was not ok in the averaging window,
    or the digitizer moved relative to the patient marker."""


class PlanError(InputError):
    """An implant plan is malformed (sizes, sites, points)."""


class UnsafePlanError(DentnavError):
    """A plan violates a safety margin and no explicit override was given."""


class CaseError(DentnavError):
    """A patient case directory is missing, corrupted or inconsistent."""


class ProcedureOrderError(CaseError):
    """A procedure step was attempted before the steps it depends on."""


class TrajectoryError(DentnavError):
    """A motion profile cannot be generated within the given limits."""


class RobotModelError(DentnavError):
    """A robot model (URDF) lacks an expected frame or joint limit."""


class ReachabilityError(DentnavError):
    """A target lies outside the arm's reachable or dexterous workspace."""


class DeviceError(DentnavError):
    """A hardware device or optional package is missing or not responding."""


class ModelFileError(FileFormatError):
    """A trained model file is missing, corrupt or from another model version."""


class RecordingError(FileFormatError):
    """A session recording is corrupted or truncated.

    ``last_good`` is the sequence number of the last record that passed its CRC
    (``None`` when not even the header is readable) and ``offset`` the byte offset
    where the bad data starts; a replay can stop at ``last_good``.
    """

    def __init__(
        self,
        message: str | None = None,
        *,
        last_good: int | None = None,
        offset: int | None = None,
        **kwargs: Any,
    ) -> None:
        self.last_good = last_good
        self.offset = offset
        super().__init__(message, **kwargs)


class NetworkError(DentnavError, OSError):
    """A network address cannot be bound or reached (port in use, unknown host...)."""


__all__ = [
    "CalibrationError",
    "CaseError",
    "DentnavError",
    "DeviceError",
    "DigitizationError",
    "FileAccessError",
    "FileFormatError",
    "GeometryError",
    "InputError",
    "ModelFileError",
    "NetworkError",
    "PlanError",
    "ProcedureOrderError",
    "ReachabilityError",
    "RecordingError",
    "RegistrationError",
    "RobotModelError",
    "ShapeError",
    "TrackingError",
    "TrajectoryError",
    "TransformError",
    "UnitsError",
    "UnsafePlanError",
]
