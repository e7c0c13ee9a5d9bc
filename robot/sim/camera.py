"""The fixed stereo IR camera of the robot simulation: renders the LEDs the arm and the jaw carry.

:class:`LoopCamera` is the navigation layer's :class:`navigation.sim.camera.SimulatedStereoCamera`
with the closed-loop options of both simulated worlds (:meth:`SimCameraConfig.realtime
<navigation.sim.camera.SimCameraConfig.realtime>`: the read noise from a pool of pre-drawn fields,
≈ 1 ms a stereo frame, the statistics of the exact path, :mod:`navigation.sim.sensor`) plus
per-image **centroid noise**: every LED spot centre is displaced in each image independently by
a Gaussian of ``centroid_noise_px`` [px] per axis before it is drawn, the stated 0.1 px of the
tracking budget (the image noise alone gives ≈ 0.01 px on these bright spots).

What is robot-specific stays here: :class:`MarkerScene` places marker geometries (by role) at
poses in ``cam`` and renders them, optionally occluding a role's LEDs;
:class:`SimulatedPoseFeed` exposes them at the camera rate and delivers the tracked poses after
the latency, in-process or through :mod:`robot.sim.camera_worker`.  Units: m, px, s.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from navigation.markers.geometry import MarkerGeometry
from navigation.sim.camera import REALTIME_NOISE_POOL, SimCameraConfig, SimulatedStereoCamera
from navigation.sim.freehand import Occlusion  # the one occlusion type (re-exported)
from navigation.tracking.tracker import Tracker
from navigation.vision.camera import StereoRig
from navigation.vision.frames import StereoFrame
from planning.errors import InputError
from planning.se3 import Array, invert
from robot.tracked_axis import PoseFeed, TrackedFrame


class LoopCamera(SimulatedStereoCamera):
    """The robot scene's camera (module docstring): ``config`` (default
    :meth:`SimCameraConfig.realtime`) with ``centroid_noise_px`` [px] and ``pool`` read-noise
    fields per camera."""

    def __init__(
        self,
        rig: StereoRig,
        config: SimCameraConfig | None = None,
        seed: int = 0,
        centroid_noise_px: float = 0.1,
        pool: int = REALTIME_NOISE_POOL,
    ) -> None:
        base = config or SimCameraConfig.realtime()
        super().__init__(
            rig, replace(base, centroid_noise_px=centroid_noise_px, noise_pool=pool), seed
        )
        self.centroid_noise_px = self.config.centroid_noise_px


class MarkerScene:
    """Marker geometries by role (e.g. ``{"tool": T, "patient": L}``) rendered by a camera at
    poses ``T_cam_<role>`` [m]."""

    def __init__(self, camera: SimulatedStereoCamera, markers: Mapping[str, MarkerGeometry]):
        if not markers:
            raise InputError(field="markers", value="none", expected="at least one role")
        self.camera = camera
        self.markers = dict(markers)
        self.roles = tuple(self.markers)
        self._normals = {
            r: (np.array([0.0, 0.0, 1.0]) if m.normal is None else np.asarray(m.normal, float))
            for r, m in self.markers.items()
        }

    def render(
        self,
        T_cam: Mapping[str, Array],
        timestamp: float,
        occluded: Mapping[str, ArrayLike] | None = None,
        stray: int = 0,
    ) -> StereoFrame:
        """One frame of the roles in ``T_cam`` (role → ``T_cam_<role>``); ``occluded``: role →
        the LED indices hidden (all LEDs when ``True``)."""
        leds, normals, hidden = [], [], []
        for role, T in T_cam.items():
            geom = self.markers.get(role)
            if geom is None:
                raise InputError(
                    field="role", value=role, expected="one of " + ", ".join(self.roles)
                )
            R, p = T[:3, :3], T[:3, 3]
            leds.append(geom.leds @ R.T + p)
            normals.append(np.broadcast_to(R @ self._normals[role], geom.leds.shape))
            mask = np.zeros(len(geom.leds), bool)
            occ = None if occluded is None else occluded.get(role)
            if occ is True:
                mask[:] = True
            elif occ is not None and occ is not False:
                mask[np.asarray(occ, dtype=int)] = True
            hidden.append(mask)
        return self.camera.render(
            np.concatenate(leds), np.concatenate(normals), np.concatenate(hidden), stray, timestamp
        )


class SimulatedPoseFeed(PoseFeed):
    """The camera in the loop: renders the markers at their TRUE poses in the PyBullet world at
    ``fps`` [Hz], tracks each frame with the real :class:`~navigation.tracking.tracker.Tracker` and
    delivers it ``latency`` [s] after its exposure, ± a uniform ``latency_jitter`` [s] drawn per
    frame (seeded by ``seed``; deliveries stay in exposure order).  ``clock_offset`` [s]: the
    camera's clock against the robot's (the error model's ``camera_clock_offset_ms``, unknown
    to the controller): a frame exposed at robot time ``t`` is stamped ``t + clock_offset``
    (its marker poses too) and paired with the joints the robot logged at the stamp (its
    joint log, interpolated; the latest joints when the stamp lies ahead of the delivery).  The tracker re-fits each marker pose with
    the stereo camera's anisotropic noise (``TrackerConfig.refine_poses``,
    :mod:`navigation.tracking.pose_refine`).
    ``worker``: a :class:`~robot.sim.camera_worker.CameraWorker` that renders and tracks in
    another process (the same frames; ``scene`` / ``tracker`` are then unused).

    ``poses``: role → a function returning ``T_base_<role>`` now (from the world's link frames);
    ``T_base_cam``: the camera's TRUE pose (the simulation's, not the hand-eye estimate);
    ``names``: role → marker name in the tracker's results.
    """

    def __init__(
        self,
        scene: MarkerScene,
        tracker: Tracker,
        poses: Mapping[str, Callable[[], Array]],
        T_base_cam: Array,
        names: Mapping[str, str],
        *,
        fps: float = 60.0,
        latency: float = 0.02,
        occlusions: Sequence[Occlusion] = (),
        stray: int = 0,
        worker: Any = None,
        latency_jitter: float = 0.0,
        seed: int = 0,
        clock_offset: float = 0.0,
    ) -> None:
        if not (math.isfinite(fps) and 1.0 <= fps <= 1000.0):
            raise InputError(field="fps", value=fps, expected="1–1000 Hz")
        if not (math.isfinite(latency) and 0.0 <= latency <= 1.0):
            raise InputError(field="latency", value=latency, expected="0–1 s")
        self.scene, self.tracker = scene, tracker
        self.poses = dict(poses)
        self.T_cam_base = invert(T_base_cam)
        self.names = dict(names)
        if not (math.isfinite(latency_jitter) and 0.0 <= latency_jitter <= latency):
            raise InputError(
                field="latency_jitter", value=latency_jitter, expected=f"0–{latency:g} s"
            )
        if not (math.isfinite(clock_offset) and abs(clock_offset) <= 0.1):
            raise InputError(field="clock_offset", value=clock_offset, expected="within ±0.1 s")
        self.fps, self.latency = float(fps), float(latency)
        self.clock_offset = float(clock_offset)
        self._joint_log: deque[tuple[float, Array]] = deque(maxlen=2000)  # (t, q) per poll
        self.latency_jitter = float(latency_jitter)
        self._jitter_rng = np.random.default_rng([seed, 0x1A7E])
        self._last_due = -math.inf
        self.occlusions = list(occlusions)
        self.stray = stray
        self.worker = worker
        self._next = -math.inf
        self._queue: deque[tuple[float, TrackedFrame]] = deque()
        self.render_time = 0.0  # wall time spent rendering / tracking [s]
        self.track_time = 0.0
        self.rendered = 0

    @property
    def period(self) -> float:
        return 1.0 / self.fps

    def _exposure(self, t: float) -> tuple[dict[str, Array], dict[str, object]]:
        T_cam = {r: self.T_cam_base @ f() for r, f in self.poses.items()}
        occ: dict[str, object] = {}
        for o in self.occlusions:
            if o.start <= t < o.end:
                occ[o.role] = True if o.leds is None else o.leds
        return T_cam, occ

    def _collect(self, fid: int, t: float, q: Array) -> TrackedFrame:
        w = self.worker
        r0, k0 = w.render_time, w.track_time
        poses = w.result(fid)
        self.render_time += w.render_time - r0
        self.track_time += w.track_time - k0
        self.rendered += 1
        return TrackedFrame(t, poses, np.array(q, dtype=float))

    def capture(self, t: float, q: Array) -> TrackedFrame:
        """Expose, render and track one frame now (no latency), stamped on the camera's clock
        (``t + clock_offset``) and paired with ``q``."""
        T_cam, occ = self._exposure(t)
        stamp = t + self.clock_offset
        if self.worker is not None:
            return self._collect(
                self.worker.submit(T_cam, stamp, occ or None, self.stray), stamp, q
            )
        t0 = time.perf_counter()
        frame = self.scene.render(T_cam, stamp, occ or None, self.stray)
        t1 = time.perf_counter()
        markers = self.tracker.process(frame).markers
        self.track_time += time.perf_counter() - t1
        self.render_time += t1 - t0
        self.rendered += 1
        poses = {role: markers[name] for role, name in self.names.items()}
        return TrackedFrame(stamp, poses, np.array(q, dtype=float))

    def joints_at(self, t: float) -> Array | None:
        """The joints the robot logged at ``t`` [s] (linear between polls; the nearest end
        outside the log; ``None`` before any poll)."""
        log = self._joint_log
        if not log:
            return None
        if t <= log[0][0]:
            return log[0][1].copy()
        if t >= log[-1][0]:
            return log[-1][1].copy()
        ts = np.fromiter((e[0] for e in log), float, len(log))
        k = int(np.searchsorted(ts, t))
        (t0, q0), (t1, q1) = log[k - 1], log[k]
        f = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
        return q0 + f * (q1 - q0)

    def _paired(self, frame: TrackedFrame) -> TrackedFrame:
        """``frame`` with the joints the robot logged at its stamp (a clock offset)."""
        if self.clock_offset == 0.0:
            return frame
        q = self.joints_at(frame.timestamp)
        return frame if q is None else frame._replace(q=q)

    def poll(self, t: float, q: Array) -> list[TrackedFrame]:
        self._joint_log.append((t, np.array(q, dtype=float)))
        if t + 1e-9 >= self._next:
            due = t + self.latency
            if self.latency_jitter > 0.0:
                due += self._jitter_rng.uniform(-self.latency_jitter, self.latency_jitter)
            due = self._last_due = max(due, self._last_due)
            if self.worker is not None:  # rendered and tracked meanwhile; collected when due
                T_cam, occ = self._exposure(t)
                stamp = t + self.clock_offset
                fid = self.worker.submit(T_cam, stamp, occ or None, self.stray)
                self._queue.append((due, (fid, stamp, np.array(q, dtype=float))))
            else:
                self._queue.append((due, self.capture(t, q)))
            self._next = (t if not math.isfinite(self._next) else self._next) + self.period
            if self._next <= t:  # fell behind (a long gap between polls): resynchronise
                self._next = t + self.period
        out = []
        while self._queue and self._queue[0][0] <= t + 1e-9:
            item = self._queue.popleft()[1]
            fr = (
                self._collect(*item)
                if isinstance(item, tuple) and not isinstance(item, TrackedFrame)
                else item
            )
            out.append(self._paired(fr))
        return out

    def reset_clock(self) -> None:
        """Drop queued frames and start a new exposure at the next poll."""
        while self._queue:
            item = self._queue.popleft()[1]
            if self.worker is not None and not isinstance(item, TrackedFrame):
                self.worker.result(item[0])  # keep the worker's queue in order
        self._next = -math.inf
        self._last_due = -math.inf


__all__ = ["LoopCamera", "MarkerScene", "Occlusion", "SimulatedPoseFeed"]
