"""The station's send pacing: frames handed to the clients at a steady cadence (a de-jitter
buffer).

A camera exposes its frames at a steady rate (48 Hz: 20.8 ms apart), but the time from an
exposure to its ``frame`` message being ready varies with the tracking (1–3.4 ms of decode and
tracking alone, more when the machine is loaded).  Sent as soon as ready, two consecutive
frames can reach a page less than one display refresh apart (16.7 ms at 60 Hz: only 4.2 ms of
jitter is needed at 48 Hz), and the page then paints only the newer: a camera frame never
displayed.  :class:`SendPacer` instead schedules each frame that carries its exposure time on
the wall clock (``exposure_unix_ms``, a camera that stamps it) at *exposure +*
:data:`SEND_DELAY`, so the sends keep the camera's cadence; a frame ready after its slot is sent
at once (counted as ``late``); and no frame is scheduled less than :data:`MIN_GAP` (one 60 Hz
refresh and a margin) after the frame before it, so that a late frame does not meet its
neighbour within a refresh either (counted as ``spaced`` when held for that; not for a camera
faster than the gap, whose frames cannot all be painted anyway; the event loop keeps the
scheduled times but a busy loop may still send two back to back).  The price is the delay itself on the latency
(a few ms, inside the 30 ms p95 budget of ``dentnav bench navigate``); frames without an
exposure stamp are sent when ready, as before (nothing to pace them against).

The server (:mod:`navigation.station.server`) asks :meth:`SendPacer.due` for each frame and
publishes it on its event loop at that time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from planning.errors import InputError

#: The de-jitter delay [s] from a frame's exposure to its send: 8 ms.  Source: the station's
#: exposure → message-ready work on ``dentnav bench navigate``'s replayed 640×480 recording
#: (decode, tracking, guidance and its uncertainty, JSON) takes p50 3.9 / p95 4.6 / p99 5.0 ms
#: of CPU (thread time of the tracking thread, measured once by a diagnostic wrapper on this
#: project's 2-core machine; the bench's ``ready_ms`` is wall time and includes preemption), and on that machine the two pages'
#: browsers preempt it by up to ≈ 3 ms more (the bench's ``track_ms`` p50 1.2 vs p95 3.4 ms at
#: a quiet load).  A frame ready up to 8 ms after its exposure keeps its slot exactly; one later
#: by less than 4.2 ms (a 48 Hz period minus a 60 Hz refresh) still does not meet the next
#: frame within a refresh.  It adds ≈ 8 ms − the ready time (≈ 4 ms) to the median latency.
SEND_DELAY = 0.008
#: The largest delay accepted [s]: beyond a few camera periods it is a buffer, not de-jitter.
MAX_SEND_DELAY = 0.1
#: The least time [s] between two paced frames' sends: a 60 Hz display's refresh (16.7 ms, the
#: headless Chromium pages' and a common monitor's) + 0.8 ms for the page's handling (the
#: message handler's p50 0.4–0.6 ms).  Two frames sent further apart than a refresh cannot be
#: painted in the same one by a page that keeps up with its display.
MIN_GAP = 0.0175


@dataclass
class PacerStats:
    """Frames paced (ready for their slot), late (ready after it), spaced (of either, held
    for :data:`MIN_GAP` after the frame before) and unstamped (no exposure stamp: sent when
    ready)."""

    paced: int = 0
    late: int = 0
    spaced: int = 0
    unstamped: int = 0


class SendPacer:
    """When to send each frame (module docstring).

    Args:
        delay: the de-jitter delay [s] after the exposure, or ``None`` to send every frame
            when ready (no pacing).
        min_gap: the least time [s] between two paced frames' sends (:data:`MIN_GAP`).
    """

    def __init__(self, delay: float | None = SEND_DELAY, min_gap: float = MIN_GAP) -> None:
        if delay is not None and not (
            isinstance(delay, int | float) and math.isfinite(delay) and 0 <= delay <= MAX_SEND_DELAY
        ):
            raise InputError(
                field="send_delay", value=delay, expected=f"None or 0–{MAX_SEND_DELAY} s"
            )
        if not (isinstance(min_gap, int | float) and 0 <= min_gap <= MAX_SEND_DELAY):
            raise InputError(field="min_gap", value=min_gap, expected=f"0–{MAX_SEND_DELAY} s")
        self.delay = None if delay is None else float(delay)
        self.min_gap = float(min_gap)
        self.stats = PacerStats()
        self._last: tuple[float, float] | None = None  # (exposure, due) [s] of the last frame

    def due(self, exposure_unix_ms: float | None, now: float) -> float:
        """The wall-clock time [s, ``time.time()``] to send a frame ready at ``now`` [s] whose
        camera exposure was ``exposure_unix_ms`` [ms] (``None``: not stamped): its slot,
        exposure + delay, or ``now`` when that is past, and in either case not before
        :attr:`min_gap` after the last frame's send (held at most ``min_gap`` for that); ``now``
        without pacing."""
        if self.delay is None or exposure_unix_ms is None:
            self.stats.unstamped += exposure_unix_ms is None
            return now
        exposure = float(exposure_unix_ms) * 1e-3
        slot = exposure + self.delay
        last = self._last
        if slot >= now:
            self.stats.paced += 1
            due = slot
        else:
            self.stats.late += 1
            due = now
        if last is not None and exposure - last[0] >= self.min_gap and last[1] + self.min_gap > due:
            self.stats.spaced += 1
            due = min(last[1] + self.min_gap, due + self.min_gap)
        self._last = (exposure, due)
        return due


__all__ = ["MAX_SEND_DELAY", "MIN_GAP", "SEND_DELAY", "PacerStats", "SendPacer"]
