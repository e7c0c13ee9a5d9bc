"""``dentnav bench navigate``, the camera side: the recording made once at start and its replay
at a camera's pace with exposure stamps (:mod:`dentnav.cli.bench_navigate`, steps 1 and 2)."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any


def make_recording(path: Path, frames: int, rate: float, seed: int) -> tuple[Any, Any, Any]:
    """Record ``frames`` rendered pairs of the simulated freehand session to ``path``;
    returns (world, calibrated chain, calibration) for the replay's tracker and guidance."""
    import numpy as np

    from dentnav.cli.navigate import FreehandLiveSource
    from navigation.guidance.chain import TransformChain
    from navigation.sim.calibration import CalibrationConfig, calibrate
    from navigation.sim.world import SimWorld
    from navigation.tracking.recording import Recorder

    world = SimWorld.default(seed=seed)
    # no marker characterisation: this world has no error model, its markers are their design
    # (the replay's tracker knows it exactly) — 432 rendered frames at start-up for nothing
    no_char = CalibrationConfig(characterise_markers=False)
    cal = calibrate(world, np.random.default_rng([seed, 0xCA1]), no_char)
    imp = world.implant
    chain = TransformChain(imp.T_ct_path, cal.T_ct_patient, cal.T_tool_tip)
    src = FreehandLiveSource(world, fps=rate, seed=seed, chain=chain)
    info = {"source": "sim freehand (dentnav bench navigate)", "rate_hz": rate}
    with Recorder(path, frames=True, info=info) as rec:
        for _ in range(frames):
            pf = src.read()
            while not rec.record(pf.timestamp, pf.poses, frame=src.last_frame, index=pf.index):
                time.sleep(0.01)  # the writer's queue is full: wait (not timed)
    return world, chain, cal


#: The camera's host buffer: the newest whole image is kept until the host takes it, as a
#: machine-vision driver in its drop-frames grab mode does (FlyCapture2's ``DROP_FRAMES``
#: for the paper's Bumblebee2, Spinnaker's ``NewestOnly``): a frame exposed while the host
#: was busy is handed over late — the lateness counts in its latency — and only frames
#: overwritten by a newer one are lost.  ``False``: no buffer, a frame the host is even
#: 0.1 ms late for is lost (the bench's model until 2026-12-18, pessimistic).
NEWEST_FRAME_BUFFER = True


def next_period(now: float, t0: float, period: float, last: int, buffered: bool) -> int:
    """The camera period to hand the host at ``now`` [s] (periods exposed at ``t0 + k·period``;
    ``last``: the one handed before): with a buffer the newest already exposed, if newer than
    ``last``, else the next to come; without one the next to come."""
    elapsed = (now - t0) / period
    k = math.floor(elapsed + 1e-9) if buffered else math.ceil(elapsed - 1e-9)
    return max(last + 1, k)


class ReplayCamera:
    """The recorded pairs at a camera's pace (module docstring, step 2): one per period of
    the wall clock, looping; each tracked and returned as a pose frame whose ``extra`` holds
    its exposure stamp.  A frame source for :class:`~navigation.station.server.StationServer`
    with ``paced=False``.  ``buffered``: :data:`NEWEST_FRAME_BUFFER`."""

    def __init__(
        self, path: Path, tracker: Any, rate: float, buffered: bool = NEWEST_FRAME_BUFFER
    ) -> None:
        from navigation.tracking.replay import RecordingFrameSource

        self.path, self.tracker, self.period = path, tracker, 1.0 / rate
        self.buffered = buffered
        self._open = RecordingFrameSource
        self.frames = RecordingFrameSource(path)
        self.t0: float | None = None
        self.k = -1
        self.skipped = 0
        self.track_ms: list[float] = []
        self.exposures: list[float] = []
        #: exposure → ready [ms] of each frame: until the station, done with it (state,
        #: message, handed to the event loop), reads the next one
        self.ready_ms: list[float] = []
        self.stop = threading.Event()

    def _next_pair(self) -> Any:
        fr = self.frames.read()
        if fr is None:  # loop the recording
            self.frames.close()
            self.frames = self._open(self.path)
            fr = self.frames.read()
        return fr

    def read(self) -> Any:
        import dataclasses

        from navigation.tracking.pose_source import PoseFrame

        if self.stop.is_set():
            return None
        now = time.time()
        if len(self.ready_ms) < len(self.exposures):
            self.ready_ms.append((now - self.exposures[-1]) * 1e3)
        if self.t0 is None:
            self.t0 = now
        k = next_period(now, self.t0, self.period, self.k, self.buffered)
        if k > self.k + 1:  # periods overwritten while the last frame was processed: lost
            self.skipped += k - self.k - 1
        self.k = k
        exposure = self.t0 + k * self.period
        delay = exposure - time.time()
        if delay > 0 and self.stop.wait(delay):
            return None
        w0 = time.perf_counter()
        pair = dataclasses.replace(self._next_pair(), timestamp=k * self.period, index=k)
        res = self.tracker.process(pair)
        self.track_ms.append((time.perf_counter() - w0) * 1e3)
        self.exposures.append(exposure)
        return PoseFrame(k * self.period, res.markers, k, None,
                         {"step": "bench: replayed recording", "exposure_unix_ms": exposure * 1e3})  # fmt: skip

    def close(self) -> None:
        self.frames.close()
