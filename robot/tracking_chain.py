"""The calibrated chain from the camera to the planned path, with the online camera estimate.

One set of calibrated values (:class:`ChainCalibration`: the hand-eye ``T_flange_tool`` and
``T_base_cam``, the registration ``T_ct_patient``, the plan ``T_ct_path``) applied to tracked
frames (:class:`TrackingChain`):

* *where the camera is* — every tool-marker frame gives the camera's pose through the robot's
  kinematics at the exposure, ``T_base_flange(q) · T_flange_tool · T_cam_tool⁻¹``
  (:meth:`TrackingChain.camera_from_tool`), averaged
  (:class:`~navigation.tracking.pose_filter.StaticPoseMean`, the hand-eye ``T_base_cam`` as its
  prior) when the camera is estimated online;
* *the planned axis in base* — ``T_base_cam · T_cam_patient · T_ct_patient⁻¹ · T_ct_path``
  (:meth:`TrackingChain.T_base_path`).

:class:`robot.tracked_axis.TrackedAxis` runs the control chain and any diagnostic ones (the
same frames with some values replaced, e.g. by the truth).  Units: m, rad, s.
"""

from __future__ import annotations

from typing import NamedTuple

from navigation.tracking.pose_filter import StaticPoseMean
from planning.se3 import Array, invert, validate_transform


class ChainCalibration(NamedTuple):
    """The calibrated values of the chain [m]: hand-eye (``T_flange_tool``, ``T_base_cam``),
    registration (``T_ct_patient``) and plan (``T_ct_path``)."""

    T_flange_tool: Array
    T_base_cam: Array
    T_ct_patient: Array
    T_ct_path: Array

    def validated(self) -> ChainCalibration:
        return ChainCalibration(*(validate_transform(T, n) for T, n in zip(self, self._fields)))


class TrackingChain:
    """One set of calibrated values applied to the shared frames (module docstring).

    ``online``: estimate the camera from the tool-marker frames (else the hand-eye
    ``T_base_cam`` only); ``camera_tau`` [s]: the estimate's fading memory (``inf`` = running
    mean); ``camera_prior`` [s]: the weight of the hand-eye ``T_base_cam`` in it.
    """

    def __init__(
        self,
        calib: ChainCalibration,
        online: bool = True,
        camera_tau: float = float("inf"),
        camera_prior: float = 1.0,
    ) -> None:
        self.calib = calib.validated()
        self.online = online
        self.camera_tau, self.camera_prior = camera_tau, camera_prior
        self.camera = StaticPoseMean(camera_tau, self.calib.T_base_cam, camera_prior)
        self.T_patient_path = invert(self.calib.T_ct_patient) @ self.calib.T_ct_path

    def camera_from_tool(self, T_base_flange: Array, T_cam_tool: Array) -> Array:
        """The camera pose one tool-marker frame gives (4×4)."""
        return T_base_flange @ self.calib.T_flange_tool @ invert(T_cam_tool)

    def on_tool(
        self, T_base_flange: Array, T_cam_tool: Array, t: float, dt: float, accept: bool = True
    ) -> None:
        """Fold one tool-marker frame into the online camera estimate (unless not ``accept``)."""
        if self.online and accept:
            self.camera.update(self.camera_from_tool(T_base_flange, T_cam_tool), t, dt)

    @property
    def T_base_cam(self) -> Array:
        """The camera's pose in ``base``: the online estimate, or the hand-eye value."""
        return self.camera.value if self.online else self.calib.T_base_cam

    def T_base_path(self, T_cam_patient: Array) -> Array:
        """The planned path frame in ``base`` for a patient-marker pose in ``cam``."""
        return self.T_base_cam @ T_cam_patient @ self.T_patient_path

    def set_registration(self, T_ct_patient: Array) -> None:
        """Replace the registration (after digitizing the fiducials)."""
        c = self.calib._replace(T_ct_patient=validate_transform(T_ct_patient, "T_ct_patient"))
        self.calib = c
        self.T_patient_path = invert(c.T_ct_patient) @ c.T_ct_path

    def restart_camera(self, T_base_cam: Array) -> None:
        """The camera re-registered to the base: the hand-eye ``T_base_cam`` replaced and the
        online estimate restarted from it."""
        T = validate_transform(T_base_cam, "T_base_cam")
        self.calib = self.calib._replace(T_base_cam=T)
        self.camera = StaticPoseMean(self.camera_tau, T, self.camera_prior)


__all__ = ["ChainCalibration", "TrackingChain"]
