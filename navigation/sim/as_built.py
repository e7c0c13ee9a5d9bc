"""The operating field as built: markers as manufactured, the rig as calibrated, the stent as
scanned.

What an :class:`~navigation.sim.error_model.ErrorModel` changes in a simulated world, apart
from the camera's noise: each marker's LEDs off their design (:func:`manufactured`), the
tracker's stereo rig from the project's own chessboard calibration (:func:`calibrated_rig`)
and the stent's beads localised in the CT and the stent reseated
(:func:`~navigation.sim.stent_scan.scan_stent`).  :func:`as_built` draws them all for one
world (seeded); :func:`navigation.sim.world.apply_errors` gives them to a
:class:`~navigation.sim.world.SimWorld`, and the robot's scene (:mod:`robot.sim.scene`) uses
the first two.  The camera renders the truth; the tracker knows the design — until the
freehand calibration characterises the markers from its own points
(:mod:`navigation.sim.characterisation`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from navigation.markers.geometry import MarkerGeometry
from navigation.sim.camera import SimCameraConfig, SimulatedStereoCamera, chessboard_poses
from navigation.sim.error_model import ErrorModel
from navigation.sim.stent_scan import StentScan, scan_stent
from navigation.vision.camera import StereoRig


def manufactured(marker: MarkerGeometry, sigma: float, rng: np.random.Generator) -> MarkerGeometry:
    """``marker`` as built: each LED off its design position by ``sigma`` [m] per axis."""
    if sigma == 0.0:
        return marker
    return replace(marker, leds=marker.leds + rng.normal(0.0, sigma, marker.leds.shape))


_CALIBRATED: dict[tuple[bytes, int, int, float], StereoRig] = {}


def _rig_key(rig: StereoRig) -> bytes:
    """The rig's defining numbers as bytes (its fields only: a pickle would also hold the
    cached rectification once it was used, and never hit again)."""
    parts = []
    for cam in (rig.left, rig.right):
        parts += [np.asarray(cam.K, float), np.asarray(cam.dist, float),
                  np.asarray(cam.image_size, float)]  # fmt: skip
    parts += [np.asarray(rig.R, float), np.asarray(rig.T, float)]
    return b"".join(np.ascontiguousarray(a).tobytes() for a in parts)


def calibrated_rig(rig: StereoRig, seed: int, pairs: int, board_scale_error: float) -> StereoRig:
    """The project's own stereo calibration of ``rig``: ``pairs`` simulated chessboard views
    (fresh sensor noise, seeded) of a 9×6 board whose printed squares are
    ``1 + board_scale_error`` times the nominal 20 mm the calibration is told.  Memoised
    per rig, seed and settings (a campaign calibrates each trial's rig once)."""
    from navigation.vision.stereo_calib import Chessboard, calibrate_stereo

    key = (_rig_key(rig), int(seed), int(pairs), float(board_scale_error))
    if key not in _CALIBRATED:
        cols, rows, nominal = 9, 6, 0.020
        printed = nominal * (1.0 + board_scale_error)
        cam = SimulatedStereoCamera(rig, SimCameraConfig(), seed=seed)
        views = [
            cam.render_chessboard(T, cols, rows, printed)
            for T in chessboard_poses(rig, cols, rows, printed, pairs, seed=seed)
        ]
        if len(_CALIBRATED) > 64:
            _CALIBRATED.clear()
        _CALIBRATED[key] = calibrate_stereo(views, Chessboard(cols, rows, nominal)).rig
    return _CALIBRATED[key]


class AsBuilt(NamedTuple):
    """One world's errors as built (module docstring).

    true_markers: role → the marker as manufactured.  tracker_rig: the calibrated rig
    (``None``: the tracker is given the true rig).  led_tolerance_spec: the stated LED
    tolerance [m] (the σ the markers were drawn with).  stent: the stent as scanned and
    seated; its ``localised_ct`` are the plan's fiducials.
    """

    true_markers: dict[str, MarkerGeometry]
    tracker_rig: StereoRig | None
    led_tolerance_spec: float
    stent: StentScan


def as_built(
    markers: Mapping[str, MarkerGeometry],
    rig: StereoRig,
    fiducials: Mapping[str, ArrayLike],
    seed: int,
    errors: ErrorModel,
) -> AsBuilt:
    """The markers (role → design), the rig and the plan's TRUE ``fiducials`` [m, ct] of a
    world seeded ``seed``, as built under ``errors``: the markers as manufactured, for
    ``stereo_calibration = "calibrated"`` the rig from the project's own calibration, the
    stent scanned and seated (``ct_localisation = "segmented"``: CT-localised fiducials)."""
    rng = np.random.default_rng([int(seed), 0x1ED5])
    sigma = errors.led_position_error_mm * 1e-3
    true = {role: manufactured(g, sigma, rng) for role, g in markers.items()}
    tracker_rig = None
    if errors.stereo_calibration == "calibrated":
        tracker_rig = calibrated_rig(
            rig, int(seed) % 2**32, errors.calibration_pairs, errors.board_scale_error
        )
    stent = scan_stent(fiducials, errors, [int(seed), 0xC7])
    return AsBuilt(true, tracker_rig, sigma, stent)


__all__ = ["AsBuilt", "as_built", "calibrated_rig", "manufactured"]
