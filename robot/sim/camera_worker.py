"""The simulated camera and tracker in a worker process (the tracker thread of a real system).

A real navigation system tracks in its own thread while the 1 kHz control loop runs; the frame
reaches the controller ``latency`` after its exposure.  :class:`CameraWorker` does the same for
the simulation: the control process computes the TRUE marker poses at each exposure (from
PyBullet) and sends them to a worker process, which renders the stereo images
(:class:`~robot.sim.camera.LoopCamera`) and tracks them (:class:`~navigation.tracking.tracker.Tracker`,
which re-fits the poses with the stereo noise, :mod:`navigation.tracking.pose_refine`); the control
process collects the poses when the frame is due — blocking if the worker is late, so the
result does not depend on the timing: the same seed gives the same frames as rendering in-process (the
camera's random draws happen in the same order).

On two cores this takes the ~3 ms per frame of rendering and tracking off the control loop.
Units: m, s.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from collections.abc import Mapping
from typing import Any

from navigation.markers.geometry import MarkerGeometry
from navigation.tracking.tracker import Tracker, TrackerConfig
from navigation.vision.camera import StereoRig
from planning.errors import DeviceError
from planning.se3 import Array


def _serve(conn, payload: dict[str, Any]) -> None:  # pragma: no cover - runs in the worker
    from robot.sim.camera import LoopCamera, MarkerScene

    camera = LoopCamera(
        payload["rig"], seed=payload["seed"], centroid_noise_px=payload["centroid_noise_px"]
    )
    scene = MarkerScene(camera, payload.get("true_markers") or payload["markers"])
    tracker = Tracker(
        payload.get("tracker_rig") or payload["rig"],
        list(payload["markers"].values()),
        payload["tracker"],
    )
    names = payload["names"]
    while True:
        msg = conn.recv()
        if msg is None:
            break
        fid, T_cam, t, occ, stray = msg
        t0 = time.perf_counter()
        frame = scene.render(T_cam, t, occ, stray)
        t1 = time.perf_counter()
        poses = tracker.process(frame).markers
        out = {role: poses[name] for role, name in names.items()}
        conn.send((fid, out, t1 - t0, time.perf_counter() - t1))
    conn.close()


class CameraWorker:
    """A worker process rendering and tracking frames (module docstring)."""

    def __init__(
        self,
        rig: StereoRig,
        markers: Mapping[str, MarkerGeometry],
        names: Mapping[str, str],
        *,
        seed: int = 0,
        centroid_noise_px: float = 0.1,
        tracker: TrackerConfig | None = None,
        true_markers: Mapping[str, MarkerGeometry] | None = None,
        tracker_rig: StereoRig | None = None,
    ) -> None:
        """``true_markers``: the markers as manufactured, rendered (default ``markers``, which
        the tracker knows); ``tracker_rig``: the rig the tracker is given (default ``rig``)."""
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        payload = {
            "rig": rig,
            "markers": dict(markers),
            "names": dict(names),
            "seed": seed,
            "centroid_noise_px": centroid_noise_px,
            "tracker": tracker,
            "true_markers": None if true_markers is None else dict(true_markers),
            "tracker_rig": tracker_rig,
        }
        self._proc = ctx.Process(target=_serve, args=(child, payload), daemon=True)
        self._proc.start()
        child.close()
        self._next = 0
        self._done: dict[int, tuple] = {}
        self.render_time = 0.0
        self.track_time = 0.0

    def submit(
        self,
        T_cam: Mapping[str, Array],
        t: float,
        occluded: Mapping[str, Any] | None = None,
        stray: int = 0,
    ) -> int:
        """Send one exposure; returns its id."""
        fid = self._next
        self._next += 1
        try:
            self._conn.send((fid, dict(T_cam), t, None if not occluded else dict(occluded), stray))
        except (BrokenPipeError, OSError) as exc:
            raise DeviceError(f"camera worker not responding: {exc}") from None
        return fid

    def result(self, fid: int) -> dict:
        """The tracked poses (role → MarkerPose) of exposure ``fid`` (waits for it)."""
        while fid not in self._done:
            try:
                got = self._conn.recv()
            except (EOFError, OSError) as exc:
                raise DeviceError(f"camera worker died: {exc}") from None
            self._done[got[0]] = got
        _, poses, tr, tk = self._done.pop(fid)
        self.render_time += tr
        self.track_time += tk
        return poses

    def close(self) -> None:
        if self._proc is not None:
            try:
                self._conn.send(None)
            except (BrokenPipeError, OSError):
                pass
            self._proc.join(timeout=2.0)
            if self._proc.is_alive():
                self._proc.terminate()
            self._conn.close()
            self._proc = None

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass


__all__ = ["CameraWorker"]
