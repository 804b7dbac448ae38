"""StreamMonitor: rates from receive times, waiting / ok / stale, and recovery."""

from __future__ import annotations

import numpy as np
import pytest

from skillformer_core.sync.monitor import Health, SequenceGaps, StreamMonitor, StampGaps


def test_rate_staleness_and_recovery() -> None:
    mon = StreamMonitor("tactile_left", stale_after_s=0.2, window_s=1.0)
    assert mon.health(0.0) is Health.WAITING and mon.status(0.0).age_s is None
    for i in range(26):  # 25 Hz for one second
        mon.record(i * 0.04)
    assert mon.rate_hz(1.0) == pytest.approx(25.0, rel=0.05)
    assert mon.health(1.05) is Health.OK
    assert mon.health(1.3) is Health.STALE  # stalled for 0.3 s > 0.2 s
    assert mon.status(5.0).rate_hz == 0.0
    mon.record(5.0)
    assert mon.health(5.01) is Health.OK
    mon.reject()
    status = mon.status(5.01)
    assert (status.received, status.rejected) == (27, 1)


def test_sequence_gaps_count_missing_messages_not_restarts() -> None:
    gaps = SequenceGaps()
    assert [gaps.observe(n) for n in (7, 8, 9, 12, 13)] == [0, 0, 0, 2, 0]
    assert gaps.observe(0) == 0 and gaps.observe(1) == 0  # the publisher restarted its counter
    assert gaps.observe(1) == 0  # a repeat is neither a gap nor a restart
    assert (gaps.missing, gaps.restarts) == (2, 1)


def _stamps(period_ms: float, n: int, jitter_ms: float = 0.0, seed: int = 0, start_ns: int = 10**12) -> list[int]:
    rng = np.random.default_rng(seed)
    return [start_ns + int((i * period_ms + rng.uniform(-jitter_ms, jitter_ms)) * 1e6) for i in range(n)]


def test_stamp_gaps_count_frames_lost_before_the_node() -> None:
    stamps = _stamps(40.0, 400, jitter_ms=4.0)  # a 25 Hz GelSight with +-4 ms stamp jitter
    lost = {50, 51, 120, 300, 301, 302}  # six frames dropped in DDS, in gaps of 2, 1 and 3
    gaps = StampGaps()
    seen = [gaps.observe(s) for i, s in enumerate(stamps) if i not in lost]
    assert gaps.missing == 6 and sum(seen) == 6 and gaps.stalls == 0
    assert 39.0 <= gaps.period_ns / 1e6 <= 41.0
    # Jitter alone never counts, nor a duplicate stamp.
    clean = StampGaps()
    for s in stamps:
        clean.observe(s)
    clean.observe(stamps[-1])
    assert clean.missing == 0


def test_stamp_gaps_stalls_and_restarts_are_not_missing_frames() -> None:
    gaps = StampGaps(max_gap_s=1.0)
    stamps = _stamps(33.3, 50)
    for s in stamps:
        gaps.observe(s)
    gaps.observe(stamps[-1] + 3 * 10**9)  # the camera stalled for 3 s
    assert gaps.missing == 0 and gaps.stalls == 1
    for s in _stamps(33.3, 20, start_ns=5 * 10**11):  # restarted driver: stamps go back, then periodic
        gaps.observe(s)
    assert gaps.missing == 0
    # Nothing counts before the period is known.
    early = StampGaps(min_intervals=8)
    for s in _stamps(40.0, 6)[::2]:
        early.observe(s)
    assert early.missing == 0 and early.period_ns is None


def test_stamp_gaps_ignore_bursts() -> None:
    # A backlog delivered in a burst (stamps 10 us apart) must not become the period: the ordinary 33 ms
    # intervals after it would each count ~3300 missing frames.
    gaps = StampGaps()
    t = 10**12
    for _ in range(20):
        t += 33_300_000
        gaps.observe(t)
    for _ in range(100):
        t += 10_000
        gaps.observe(t)
    for _ in range(30):
        t += 33_300_000
        gaps.observe(t)
    assert gaps.missing == 0
    assert gaps.period_ns == pytest.approx(33.3e6, rel=0.01)
    with pytest.raises(ValueError, match="min_interval_s"):
        StampGaps(min_interval_s=2.0, max_gap_s=1.0)


def test_monitor_reports_missing_frames_from_stamps() -> None:
    mon = StreamMonitor("tactile_left")
    for i, s in enumerate(_stamps(40.0, 100)):
        if i not in (60, 61):
            mon.record(i * 0.04, s)
    status = mon.status(4.0)
    assert status.missing_estimated == 2 and status.received == 98
    assert status.period_ms == pytest.approx(40.0, abs=0.5)
    assert StreamMonitor("rgb").status(0.0).missing_estimated == 0  # no stamps given: nothing estimated
