"""StreamMonitor: rates from receive times, waiting / ok / stale, and recovery."""

from __future__ import annotations

import pytest

from skillformer_core.monitor import Health, SequenceGaps, StreamMonitor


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
