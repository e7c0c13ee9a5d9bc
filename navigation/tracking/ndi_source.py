"""An NDI tracker (Polaris, Vega, Aurora) as a pose source, through ``scikit-surgerynditracker``.

Instead of this project's stereo IR camera, a commercial tracker can supply the marker poses
(the systems the paper compares itself with use an NDI Polaris).  :class:`NDIPoseSource`
wraps ``sksurgerynditracker.nditracker.NDITracker`` (or any object with its interface) and
yields one :class:`navigation.tracking.pose_source.PoseFrame` per ``get_frame()``:

- each tool's 4×4 matrix (NDI reports mm; converted to m) becomes a
  :class:`navigation.markers.pose.MarkerPose` named after its ROM file (``probe.rom`` →
  ``"probe"``) or after ``names=``;
- a NaN matrix (NDI's ``MISSING`` / ``DISABLED``) → status ``missing`` without a pose;
- the tool's tracking quality (NDI's RMS fit error, mm) → ``rms`` [m]; above ``max_rms``
  the pose is reported ``partial`` (degraded: typically markers hidden), never ``ok``.

The ``"dummy"`` tracker type of scikit-surgerynditracker needs no hardware and reports every
tool missing; it serves the tests.  Without the package (or its ``ndicapi`` / ``pyserial``
dependencies) the source raises :class:`planning.errors.DeviceError` with the install line.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from navigation.markers.pose import MarkerPose, MarkerStatus
from navigation.tracking.pose_source import PoseFrame, PoseSource
from planning.errors import DeviceError, FileAccessError, InputError, TransformError
from planning.se3 import orthonormalize

INSTALL_HINT = (
    "pip install scikit-surgerynditracker (it needs ndicapi, pyserial, six, scikit-surgerycore)"
)


def _one_line(text: object) -> str:
    return re.sub(r"\s+", " ", str(text)).strip()


def ndi_matrix_to_pose(
    name: str,
    tracking: Any,
    quality: float,
    timestamp: float,
    *,
    max_rms: float | None = None,
) -> MarkerPose:
    """One tool of an NDI frame as a :class:`MarkerPose`.

    ``tracking`` is a 4×4 matrix (mm) or a 1×7 row ``(qw, qx, qy, qz, x, y, z)`` (mm) when
    the tracker runs with ``use quaternions``; ``quality`` the NDI RMS error [mm] (NaN when
    missing); ``max_rms`` [m].
    """
    arr = np.asarray(tracking, dtype=np.float64)
    if arr.size == 7:
        q = arr.reshape(7)
        if not np.all(np.isfinite(q)):
            return MarkerPose.missing(name, timestamp)
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()
        T[:3, 3] = q[4:7]
    elif arr.shape == (4, 4):
        if not np.all(np.isfinite(arr)):
            return MarkerPose.missing(name, timestamp)
        T = arr.copy()
    else:
        raise TransformError(
            field=f"NDI tool {name!r}", value=f"shape {arr.shape}", expected="4×4 or 1×7 tracking"
        )
    ortho = float(np.max(np.abs(T[:3, :3].T @ T[:3, :3] - np.eye(3))))
    if ortho > 1e-3:
        raise TransformError(
            field=f"NDI tool {name!r}",
            value=f"max|RᵀR−I| = {ortho:.3g}",
            expected="a rotation (≤ 1e-3)",
        )
    T[:3, :3] = orthonormalize(T[:3, :3])
    T[:3, 3] /= 1000.0
    T[3] = (0.0, 0.0, 0.0, 1.0)
    rms = float(quality) / 1000.0 if quality is not None and math.isfinite(quality) else math.nan
    status = MarkerStatus.OK
    if max_rms is not None and math.isfinite(rms) and rms > max_rms:
        status = MarkerStatus.PARTIAL
    return MarkerPose(name, status, T, rms, (), float(timestamp))


def _tool_names(descriptions: Sequence[Any], names: Sequence[str] | None) -> list[str]:
    if names is not None:
        if len(names) != len(descriptions):
            raise InputError(
                field="names",
                value=f"{len(names)} names",
                expected=f"one per NDI tool ({len(descriptions)})",
            )
        out = [str(n) for n in names]
    else:
        out = []
        for i, d in enumerate(descriptions):
            if isinstance(d, (str, Path)) and str(d):
                out.append(Path(str(d)).stem)
            else:
                out.append(f"port{d if d is not None else i}")
    if len(set(out)) != len(out):
        raise InputError(field="names", value=out, expected="distinct tool names")
    return out


class NDIPoseSource(PoseSource):
    """Poses from an NDI tracker.

    Parameters
    ----------
    config: the scikit-surgerynditracker configuration, e.g. ``{"tracker type": "polaris",
        "romfiles": ["tool.rom", "ref.rom"], "serial port": "/dev/ttyUSB0"}`` or
        ``{"tracker type": "vega", "ip address": "...", "romfiles": [...]}`` or
        ``{"tracker type": "dummy"}``.
    names: tool names in the tracker's tool order (default: ROM file stems).
    max_rms: NDI RMS error [m] above which a pose is reported ``partial``.
    max_frames: end the stream after this many frames (``None``: until closed).
    tracker: an already constructed tracker object with the ``NDITracker`` interface
        (``get_frame``, ``get_tool_descriptions``, ``start_tracking``, ``stop_tracking``,
        ``close``); when given, ``config`` is not used to connect.
    """

    def __init__(
        self,
        config: Mapping[str, Any] | None = None,
        *,
        names: Sequence[str] | None = None,
        max_rms: float | None = None,
        max_frames: int | None = None,
        tracker: Any = None,
    ) -> None:
        if max_rms is not None and not (math.isfinite(max_rms) and max_rms > 0):
            raise InputError(field="max_rms", value=max_rms, expected="a positive error [m]")
        self.max_rms = max_rms
        self.max_frames = max_frames
        cfg = dict(config or {})
        self._dummy = cfg.get("tracker type") == "dummy"
        if tracker is None:
            if not cfg:
                raise InputError(
                    field="config", value=config, expected="an NDI tracker configuration"
                )
            tracker = self._connect(cfg)
        self.tracker = tracker
        _, descriptions = tracker.get_tool_descriptions()
        self.names = _tool_names(list(descriptions), names)
        self._tracking = False
        if not self._dummy:  # the dummy has no device to start (its TSTART raises)
            try:
                tracker.start_tracking()
            except (OSError, ValueError) as exc:
                raise DeviceError(f"NDI tracker cannot start tracking: {_one_line(exc)}") from None
            self._tracking = True
        self._count = 0
        self._closed = False

    @staticmethod
    def _connect(cfg: dict[str, Any]) -> Any:
        try:
            from sksurgerynditracker.nditracker import NDITracker
        except ImportError as exc:
            missing = getattr(exc, "name", None) or "scikit-surgerynditracker"
            raise DeviceError(
                f"NDI tracking needs scikit-surgerynditracker (missing module {missing!r}): "
                f"{INSTALL_HINT}"
            ) from None
        for rom in cfg.get("romfiles", []) or []:
            if not Path(rom).is_file():
                raise FileAccessError(
                    field="romfiles", value=str(rom), expected="an existing ROM file"
                )
        try:
            return NDITracker(cfg)
        except (KeyError, ValueError) as exc:
            raise InputError(
                field="config", value=cfg, expected=f"a valid NDI configuration ({_one_line(exc)})"
            ) from None
        except OSError as exc:
            raise DeviceError(f"NDI tracker not reachable: {_one_line(exc)}") from None

    def read(self) -> PoseFrame | None:
        if self._closed or (self.max_frames is not None and self._count >= self.max_frames):
            return None
        try:
            _, stamps, _, tracking, quality = self.tracker.get_frame()
        except (OSError, ValueError) as exc:
            raise DeviceError(f"NDI tracker stopped responding: {_one_line(exc)}") from None
        if len(tracking) != len(self.names):
            raise DeviceError(
                f"NDI tracker reported {len(tracking)} tools, expected {len(self.names)}"
            )
        finite = [float(s) for s in stamps if s is not None and math.isfinite(float(s))]
        timestamp = max(finite) if finite else 0.0
        poses = {
            name: ndi_matrix_to_pose(
                name,
                tracking[i],
                quality[i],
                float(stamps[i]) if i < len(stamps) else timestamp,
                max_rms=self.max_rms,
            )
            for i, name in enumerate(self.names)
        }
        index = self._count
        self._count += 1
        return PoseFrame(timestamp, poses, index)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            if self._tracking:
                self.tracker.stop_tracking()
            self.tracker.close()
        except (OSError, ValueError):
            pass


__all__ = ["INSTALL_HINT", "NDIPoseSource", "ndi_matrix_to_pose"]
