"""``dentnav bench navigate``'s window and drop causes (dentnav.cli._bench_frames) on made-up
page records: a whole number of camera periods, every frame one cause.  Nothing about speed."""

from __future__ import annotations

import pytest

from dentnav.cli._bench_frames import Periods, client_frames, drop_causes, shown_frames

P = 1.0 / 48.0
T0 = 1_000_000.0  # the camera's first exposure [s, unix]


def _perfect(periods: range, vsync: float = 1000.0 / 60.0):
    """Page records of a stream that paints every frame: each arrives 4 ms after its
    exposure and is painted in the next refresh (``[seq, latency, painted, rAF ts]``)."""
    painted, received = [], []
    for seq, k in enumerate(periods):
        e = (T0 + k * P) * 1e3
        arrived = e + 4.0
        ts = (arrived // vsync + 1) * vsync  # the next refresh
        painted.append([seq, ts - e, ts, ts])
        received.append([e, arrived])
    return painted, received


@pytest.mark.parametrize("phase", [0.01, 0.3, 0.55, 0.9])
def test_a_stream_painting_every_frame_reads_the_camera_rate_exactly(phase):
    periods = Periods(T0, P)
    t_a = T0 + (100 + phase) * P
    t_b = t_a + 10.45  # 501.6 periods: counting paints over the wall length gives 501 or 502
    window = periods.window(t_a, t_b)
    assert all(t_a <= T0 + k * P < t_b for k in window)
    assert T0 + (window.start - 1) * P < t_a and T0 + window.stop * P >= t_b
    painted, received = _perfect(range(window.start - 5, window.stop + 5))
    f = client_frames(painted, received, periods, window, set(range(0, 10**4)), offset=0.0)
    assert len(f["shown"]) == len(window)
    assert len(f["shown"]) / (len(window) * P) == pytest.approx(48.0, abs=1e-9)
    assert sum(f["drop_causes"].values()) == 0
    assert f["arrival_ms"]["p50"] == pytest.approx(4.0, abs=1e-6)
    assert f["arrival_ms"]["gaps_under_vsync"] == 0


def test_each_missing_frame_has_one_cause():
    periods = Periods(T0, P)
    window = range(10, 20)
    e = {k: (T0 + k * P) * 1e3 for k in range(30)}
    tracked = set(range(30)) - {11}  # 11: its period passed while the tracker was busy
    received = [[e[k], e[k] + 3.0] for k in sorted(tracked - {12})]  # 12: replaced at the server
    painted = []
    for seq, k in enumerate(sorted(tracked - {12, 14})):  # 14: received, no rAF recorded
        ts = 5000.0 + k * 20.0 if k != 16 else 5000.0 + 15 * 20.0  # 15, 16: one rAF
        painted.append([seq, 10.0, e[k] + 10.0, ts])
    f = client_frames(painted, received, periods, window, tracked, offset=0.0)
    assert f["drop_causes"] == {
        "skipped_at_source": 1, "not_received": 1, "coalesced": 1, "not_painted": 1
    }  # fmt: skip
    assert sorted(f["shown"]) == [10, 13, 16, 17, 18, 19]  # 15 lost to 16 (the newer)


def test_the_page_clock_offset_is_taken_off():
    periods = Periods(T0, P)
    e = T0 * 1e3
    shown = shown_frames([[0, 20.0, e + 20.0, 1.0]], periods, offset=5.0)
    assert shown == {0: (15.0, e + 15.0)}


def test_drop_causes_count_only_the_frames_not_shown():
    assert drop_causes([1, 2, 3], {1, 2, 3}, {1, 2, 3}, {1, 2, 3}, {1, 2, 3}) == {
        "skipped_at_source": 0, "not_received": 0, "coalesced": 0, "not_painted": 0
    }  # fmt: skip
