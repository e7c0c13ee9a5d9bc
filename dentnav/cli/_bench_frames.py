"""``dentnav bench navigate``: the window's camera frames and what became of each one
(:mod:`dentnav.cli.bench_navigate`, step 3).

**The window is a whole number of camera periods.**  The frames counted are those *exposed*
in ``[t_a, t_b)``: the camera's periods ``k`` with ``t_a ≤ t0 + k·P < t_b``, ``expected`` of
them, spanning ``expected · P`` seconds; a client's ``fps_displayed`` is its frames of that
set it displayed over that span, and its ``dropped`` the rest.  A stream that paints every
frame reads exactly the camera rate.  (Counting paints whose *paint time* falls in the
window over the window's wall length instead gives ⌊L/P⌋ or ⌈L/P⌉ paints by the phase of the
stream: 47.94 or 48.04 for a perfect 48 Hz stream over 10.45 s.)

**Each frame not displayed has one cause** (:func:`drop_causes`), in pipeline order:
``skipped_at_source`` (its camera period passed while the tracking thread was still busy:
never tracked), ``not_received`` (tracked, but replaced in the server's pending slot before
this client could take it, or still in flight at the end), ``coalesced`` (received, but a newer
frame arrived before the page's next animation frame, which painted only that one) and
``not_painted`` (received, no animation frame after it recorded).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any


class Periods:
    """The camera's schedule: period ``k`` exposed at ``t0 + k·period`` [s]."""

    def __init__(self, t0: float, period: float) -> None:
        self.t0, self.period = t0, period

    def of(self, exposure_ms: float) -> int:
        """The period of an exposure stamp [ms, unix]."""
        return round((exposure_ms * 1e-3 - self.t0) / self.period)

    def window(self, t_a: float, t_b: float) -> range:
        """The periods exposed in ``[t_a, t_b)`` [s]."""
        first = math.ceil((t_a - self.t0) / self.period - 1e-9)
        end = math.ceil((t_b - self.t0) / self.period - 1e-9)
        return range(max(0, first), max(0, end))


def shown_frames(
    painted: Sequence[Sequence[float]], periods: Periods, offset: float = 0.0
) -> dict[int, tuple[float, float]]:
    """The frames a page displayed: period → (latency [ms], painted [ms, Python's clock]),
    per animation frame (same rAF timestamp) the newest only.  ``painted`` rows are the
    page's ``[seq, latency, painted, rAF ts]`` (``static/station.js``); ``offset`` [ms] the
    page's clock minus Python's, taken off its times (the latency is the page's paint minus
    the server's exposure stamp, so it takes the offset off too)."""
    newest: dict[float, tuple[int, float, float]] = {}
    for seq, lat, at, ts in painted:
        if ts not in newest or seq > newest[ts][0]:
            newest[ts] = (int(seq), float(lat) - offset, float(at) - offset)
    return {periods.of(at - lat): (lat, at) for _, lat, at in newest.values()}


def drop_causes(
    expected: Sequence[int],
    tracked: set[int],
    received: set[int],
    painted: set[int],
    shown: set[int],
) -> dict[str, int]:
    """Why each frame (camera period) of ``expected`` was not displayed (module docstring);
    ``painted``: frames a rAF was recorded after (newest or not), ``shown``: the displayed
    ones."""
    out = {"skipped_at_source": 0, "not_received": 0, "coalesced": 0, "not_painted": 0}
    for e in expected:
        if e in shown:
            continue
        if e not in tracked:
            out["skipped_at_source"] += 1
        elif e not in received:
            out["not_received"] += 1
        elif e in painted:
            out["coalesced"] += 1
        else:
            out["not_painted"] += 1
    return out


def client_frames(
    painted: Sequence[Sequence[float]],
    received: Sequence[Sequence[float]],
    periods: Periods,
    expected: range,
    tracked: set[int],
    offset: float,
    vsync_ms: float = 1000.0 / 60.0,
) -> dict[str, Any]:
    """One page's figures over the window's ``expected`` camera periods: the frames it
    displayed (``shown``: period → (latency, painted)), the drop causes, and its arrival
    jitter (``received`` rows ``[exposure, arrived]`` [ms, page clock]): exposure → arrival
    [ms] p50 / p95 / std, and arrival gaps shorter than one refresh (``vsync_ms``)."""
    shown = {k: v for k, v in shown_frames(painted, periods, offset).items() if k in expected}
    painted_any = {periods.of(float(at) - float(lat)) for _, lat, at, _ in painted}
    arrived = {periods.of(float(e)): (float(e), float(t) - offset) for e, t in received}
    lags = sorted(arrived[k][1] - arrived[k][0] for k in expected if k in arrived)
    times = sorted(arrived[k][1] for k in expected if k in arrived)
    gaps = [b - a for a, b in itertools.pairwise(times)]
    mean = sum(lags) / len(lags) if lags else math.nan
    return {
        "shown": shown,
        "drop_causes": drop_causes(expected, tracked, set(arrived), painted_any, set(shown)),
        "arrival_ms": {
            "p50": _q(lags, 50),
            "p95": _q(lags, 95),
            "std": math.sqrt(sum((x - mean) ** 2 for x in lags) / len(lags)) if lags else None,
            "gaps_under_vsync": sum(g < vsync_ms for g in gaps),
        },
    }


def _q(s: list[float], q: float) -> float | None:
    return float(s[min(len(s) - 1, max(0, math.ceil(q / 100.0 * len(s)) - 1))]) if s else None


__all__ = ["Periods", "client_frames", "drop_causes", "shown_frames"]
