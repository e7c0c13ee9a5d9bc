"""OpenIGTLink messages of one tracked frame, encoded with ``pyigtl`` (header version 1,
understood by every Slicer/PLUS release); :mod:`navigation.tracking.igtl_server` sends them.

Naming and status convention (see :func:`tracking_messages`)
------------------------------------------------------------

TRANSFORM messages, translation in mm, named ``<From>To<To>`` as Slicer/PLUS expect
(``ToolToReference`` maps tool coordinates to the patient-reference marker frame):

- ``ToolToCamera`` = ``T_cam_tool`` (handpiece marker);
- ``PatientToCamera`` = ``T_cam_patient`` (patient-reference marker);
- ``DigitizerToCamera`` = ``T_cam_digitizer``;
- ``ToolToReference`` = ``inv(T_cam_patient) · T_cam_tool``;
- ``DigitizerToReference`` = ``inv(T_cam_patient) · T_cam_digitizer``;
- ``TipToTool`` = ``T_tool_tip`` (tip calibration), when known;
- ``TipToReference`` = ``ToolToReference · TipToTool``, when the tip calibration is known;
- ``ReferenceToCT`` = ``T_ct_patient`` (registration), when known;
- ``TipToPath`` = ``T_path_tip`` (paper eq. 1), when the chain is available;
- ``TipUncertaintyToPath``, with the tip's predicted covariance ``Σ`` in ``path``
  (``tip_covariance``, e.g. :class:`navigation.guidance.uncertainty.TipUncertainty` ``.cov``
  or the robot's served tip): the 95 % ellipsoid as an affine transform — its linear part
  ``V · diag(√(χ²₃,₉₅ · λ))`` (``Σ = V diag(λ) Vᵀ``, λ in mm²) maps the unit sphere onto the
  ellipsoid in mm, its translation is the tip in ``path`` (zero without ``T_path_tip``): a
  unit sphere model under it in Slicer draws the bound;
- ``<Name>ToCamera`` for any other tracked marker, by its marker name.

A transform is sent only for a frame in which it is valid (every marker it involves has a pose:
status ok, partial or monocular) — never a stale pose.  Status travels in STRING messages
(pyigtl has no STATUS message, and Slicer shows STRING messages as text nodes): for every role,
``ToolStatus`` / ``PatientStatus`` / ``DigitizerStatus`` (and ``<Name>Status``) carry the
:class:`navigation.markers.pose.MarkerStatus` value — ``ok``, ``partial``, ``monocular``,
``missing`` or ``ambiguous`` — in every frame; with guidance, ``GuidanceStatus`` carries its
status and ``Guidance`` a JSON object of the figures (mm, degrees).  With a tip covariance,
``TipCovariance`` carries it in full as JSON — ``{"frame": "Path", "unit": "mm2",
"covariance": [[...] × 3], "lateral_95_mm", "depth_95_mm", "rms_mm"}`` (the message header
of OpenIGTLink 1, which this server keeps for every Slicer/PLUS release, has no metadata, and
pyigtl has no NDARRAY message).  Message timestamps are host time (seconds since 1970) of the
acquisition.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from typing import Any

import numpy as np

from navigation.markers.pose import MarkerPose, MarkerStatus
from planning.errors import DeviceError, InputError
from planning.se3 import invert

try:  # pyigtl is the optional extra ``dentnav[igtl]``
    import pyigtl
except ImportError:  # pragma: no cover - exercised only without the extra
    pyigtl = None

log = logging.getLogger(__name__)

#: χ² quantiles at 95 % for 1, 2 and 3 degrees of freedom (as navigation.guidance.uncertainty).
_CHI2_95 = {1: 3.841458820694124, 2: 5.991464547107979, 3: 7.814727903251178}

#: Marker role → the frame name used in transform names.
ROLE_FRAMES = {"tool": "Tool", "patient": "Patient", "digitizer": "Digitizer"}


def require_pyigtl() -> Any:
    if pyigtl is None:
        raise DeviceError("pyigtl is not installed; install the extra: pip install 'dentnav[igtl]'")
    return pyigtl


def transform_message(name: str, T: np.ndarray, timestamp: float) -> Any:
    """A TRANSFORM message named ``name`` for ``T`` [m] (sent in mm, float32)."""
    igtl = require_pyigtl()
    M = np.array(T, dtype=np.float64)
    M[:3, 3] *= 1000.0
    return igtl.TransformMessage(M, timestamp=timestamp, device_name=name)


def string_message(name: str, text: str, timestamp: float) -> Any:
    """A STRING message named ``name``."""
    igtl = require_pyigtl()
    return igtl.StringMessage(text, timestamp=timestamp, device_name=name)


def uncertainty_messages(
    cov_path: np.ndarray, timestamp: float, T_path_tip: np.ndarray | None = None
) -> list[Any]:
    """``TipCovariance`` (STRING, JSON in mm²) and ``TipUncertaintyToPath`` (TRANSFORM: the
    95 % ellipsoid) for the tip's covariance ``cov_path`` (3×3, ``path``) [m²] (module
    docstring).

    Raises:
        InputError: not a finite symmetric positive semi-definite 3×3 matrix.
    """
    C = np.asarray(cov_path, dtype=float)
    if C.shape != (3, 3) or not np.all(np.isfinite(C)) or not np.allclose(C, C.T, atol=1e-15):
        raise InputError(
            field="tip_covariance", value=np.shape(C), expected="a finite symmetric 3×3 [m²]"
        )
    lam, V = np.linalg.eigh(0.5 * (C + C.T))
    if lam[0] < -1e-15:
        raise InputError(
            field="tip_covariance", value=f"eigenvalue {lam[0]:.3g} m²",
            expected="positive semi-definite",
        )  # fmt: skip
    lam = np.clip(lam, 0.0, None)
    C_mm = C * 1e6
    text = {
        "frame": "Path",
        "unit": "mm2",
        "covariance": [[float(v) for v in row] for row in C_mm],
        "lateral_95_mm": float(np.sqrt(_CHI2_95[2] * max(np.linalg.eigvalsh(C_mm[:2, :2])[-1], 0))),
        "depth_95_mm": float(np.sqrt(_CHI2_95[1] * max(C_mm[2, 2], 0.0))),
        "rms_mm": float(np.sqrt(max(np.trace(C_mm), 0.0))),
    }
    E = np.eye(4)
    E[:3, :3] = V @ np.diag(np.sqrt(_CHI2_95[3] * lam * 1e6))  # the unit sphere → mm
    if T_path_tip is not None:
        E[:3, 3] = np.asarray(T_path_tip, dtype=float)[:3, 3]
    return [
        string_message("TipCovariance", json.dumps(text, separators=(",", ":")), timestamp),
        transform_message("TipUncertaintyToPath", E, timestamp),
    ]


def _pose(poses: Mapping[str, MarkerPose], name: str | None) -> np.ndarray | None:
    if name is None:
        return None
    p = poses.get(name)
    return p.T_cam_marker if p is not None and p.has_pose else None


def tracking_messages(
    poses: Mapping[str, MarkerPose],
    roles: Mapping[str, str],
    timestamp: float,
    *,
    T_tool_tip: np.ndarray | None = None,
    T_ct_patient: np.ndarray | None = None,
    T_path_tip: np.ndarray | None = None,
    guidance: Mapping[str, Any] | None = None,
    tip_covariance: np.ndarray | None = None,
) -> list[Any]:
    """The messages of one tracked frame, following the convention in the module docstring.

    ``roles`` maps a role (``tool``, ``patient``, ``digitizer``) to a marker name; markers
    without a role are sent as ``<Name>ToCamera``.  ``timestamp`` [s since 1970].
    ``guidance`` is a JSON-able mapping (its ``"status"`` entry, if any, is also sent as
    ``GuidanceStatus``).  ``tip_covariance``: the tip's covariance in ``path`` (3×3) [m²],
    sent by :func:`uncertainty_messages`.  All transforms in metres; the messages carry mm.
    """
    msgs: list[Any] = []
    role_of = {marker: role for role, marker in roles.items()}
    for marker, pose in poses.items():
        role = role_of.get(marker)
        frame = ROLE_FRAMES.get(role, role.capitalize()) if role else marker
        if pose.has_pose:
            msgs.append(transform_message(f"{frame}ToCamera", pose.T_cam_marker, timestamp))
        msgs.append(string_message(f"{frame}Status", MarkerStatus(pose.status).value, timestamp))
    T_cam_ref = _pose(poses, roles.get("patient"))
    T_cam_tool = _pose(poses, roles.get("tool"))
    T_cam_dig = _pose(poses, roles.get("digitizer"))
    if T_cam_ref is not None:
        T_ref_cam = invert(T_cam_ref)
        if T_cam_tool is not None:
            T_ref_tool = T_ref_cam @ T_cam_tool
            msgs.append(transform_message("ToolToReference", T_ref_tool, timestamp))
            if T_tool_tip is not None:
                msgs.append(transform_message("TipToReference", T_ref_tool @ T_tool_tip, timestamp))
        if T_cam_dig is not None:
            msgs.append(transform_message("DigitizerToReference", T_ref_cam @ T_cam_dig, timestamp))
    if T_tool_tip is not None:
        msgs.append(transform_message("TipToTool", T_tool_tip, timestamp))
    if T_ct_patient is not None:
        msgs.append(transform_message("ReferenceToCT", T_ct_patient, timestamp))
    if T_path_tip is not None:
        msgs.append(transform_message("TipToPath", T_path_tip, timestamp))
    if guidance is not None:
        if "status" in guidance:
            msgs.append(string_message("GuidanceStatus", str(guidance["status"]), timestamp))
        text = json.dumps(guidance, allow_nan=False, separators=(",", ":"), default=str)
        msgs.append(string_message("Guidance", text, timestamp))
    if tip_covariance is not None:
        msgs.extend(uncertainty_messages(tip_covariance, timestamp, T_path_tip))
    return msgs
