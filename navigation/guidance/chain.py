"""The transform chain from tracked markers to the drill tip in the planned path, paper eq. 1.

In DESIGN.md names (``T_a_b`` = pose of ``b`` in ``a``)::

    T_path_tip = T_path_ct · T_ct_patient · inv(T_cam_patient) · T_cam_tool · T_tool_tip

with ``T_path_ct = inv(T_ct_path)`` (the planned path: origin at the entry, z toward the
apex), ``T_ct_patient`` from paired-point registration (paper ``F_reg · F_PLM1⁻¹``),
``T_cam_patient`` / ``T_cam_tool`` tracked every frame (``F_CP``, ``F_CTool``) and
``T_tool_tip`` from tool-tip calibration (``F_ToolTip``; z along the drill axis).

:class:`TransformChain` validates and pre-multiplies the fixed part once
(``T_path_patient = T_path_ct · T_ct_patient``), so each frame costs two products.
Translations in metres.
"""

from __future__ import annotations

from numpy.typing import ArrayLike

from planning import se3
from planning.se3 import Array


def tip_in_path(
    T_ct_path: ArrayLike,
    T_ct_patient: ArrayLike,
    T_cam_patient: ArrayLike,
    T_cam_tool: ArrayLike,
    T_tool_tip: ArrayLike,
) -> Array:
    """Eq. 1 in one call: ``T_path_tip`` [m] (every input validated as a rigid transform;
    :class:`~planning.errors.TransformError` names the one at fault)."""
    return TransformChain(T_ct_path, T_ct_patient, T_tool_tip).T_path_tip(T_cam_patient, T_cam_tool)


class TransformChain:
    """The fixed part of eq. 1, applied to per-frame marker poses.

    Parameters
    ----------
    T_ct_path: planned path frame in CT [m].
    T_ct_patient: registration result [m].
    T_tool_tip: drill tip frame in the tool-marker frame [m].
    """

    def __init__(
        self, T_ct_path: ArrayLike, T_ct_patient: ArrayLike, T_tool_tip: ArrayLike
    ) -> None:
        self.T_ct_path = se3.validate_transform(T_ct_path, "T_ct_path")
        self.T_ct_patient = se3.validate_transform(T_ct_patient, "T_ct_patient")
        self.T_tool_tip = se3.validate_transform(T_tool_tip, "T_tool_tip")
        self.T_path_patient = se3.invert(self.T_ct_path) @ self.T_ct_patient

    def T_path_tip(self, T_cam_patient: ArrayLike, T_cam_tool: ArrayLike) -> Array:
        """``T_path_tip`` [m] for one frame's tracked poses (validated)."""
        Tp = se3.validate_transform(T_cam_patient, "T_cam_patient")
        Tt = se3.validate_transform(T_cam_tool, "T_cam_tool")
        return self.T_path_patient @ se3.invert(Tp) @ Tt @ self.T_tool_tip

    def T_cam_path(self, T_cam_patient: ArrayLike) -> Array:
        """Where the planned path is in the camera this frame: ``T_cam_patient · T_patient_path``
        (for display and for the robot's target)."""
        Tp = se3.validate_transform(T_cam_patient, "T_cam_patient")
        return Tp @ se3.invert(self.T_path_patient)
