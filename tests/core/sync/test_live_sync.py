"""LiveSynchronizer: sets as the core policy forms them, and recovery when stamps jump backwards."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from skillformer_core.sync.live import LiveSynchronizer

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from driver_forms import driver_form_arrivals  # noqa: E402

MS = 1_000_000


def _feed(sync: LiveSynchronizer, t0_ns: int, n: int) -> list:
    sets = []
    for i in range(n):
        t = t0_ns + i * 40 * MS
        for stream, offset in ((0, 0), (1, 3 * MS), (2, 5 * MS)):
            sets += sync.add(stream, t + offset, (stream, i))
    return sets


def test_sets_then_recovery_after_a_loop() -> None:
    sync = LiveSynchronizer(3, max_interval_ns=20 * MS)
    first = _feed(sync, 10_000 * MS, 20)
    assert len(first) >= 18 and all(s.spread_ns == 5 * MS for s in first)
    # The bag loops: stamps restart 0.8 s earlier. Without the reset nothing would ever pair again.
    second = _feed(sync, 10_000 * MS, 20)
    assert sync.clock_resets == 1
    assert len(second) >= 18
    assert [p[1] for p in second[0].payloads] == [0, 0, 0]


def test_small_reordering_is_not_a_jump() -> None:
    sync = LiveSynchronizer(3, max_interval_ns=20 * MS)
    _feed(sync, 0, 5)
    sync.add(0, 100 * MS, "late")  # 60 ms behind the newest rgb stamp: jitter, not a new timeline
    assert sync.clock_resets == 0
    assert sum(sync.dropped) >= 1  # the out-of-order message is dropped by the policy and counted


def _jittered_streams(seed: int, n: int = 120) -> list[tuple[int, int, int]]:
    """(arrival_ns, stream, stamp_ns): RGB at 30 Hz, two tactile streams at 25 Hz with publish jitter."""

    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        out.append((int(i * 33.333 * MS), 0, int(i * 33.333 * MS)))
    for stream, phase in ((1, 7), (2, 19)):
        for i in range(int(n * 0.8)):
            stamp = int((phase + i * 40.0 + rng.uniform(0.0, 12.0)) * MS)
            out.append((stamp, stream, stamp))
    return sorted(out)


def test_min_interval_bounds_emit_the_same_sets_sooner() -> None:
    from skillformer_core.live.node_config import SyncNodeConfig

    for seed in range(5):
        messages = _jittered_streams(seed)
        results = []
        for rgb_ms, tac_ms in ((0.0, 0.0), (25.0, 20.0)):
            sync = SyncNodeConfig(rgb_min_interval_ms=rgb_ms, tactile_min_interval_ms=tac_ms).make_synchronizer()
            arrival = {}
            sets, waits = [], []
            for now, stream, stamp in messages:
                arrival[(stream, stamp)] = now
                for s in sync.add(stream, stamp, None):
                    sets.append(s.stamps_ns)
                    waits.append(now - max(arrival[(i, t)] for i, t in enumerate(s.stamps_ns)))
            results.append((sets, waits, sync.bound_violations))
        (exact, exact_wait, _), (bounded, bounded_wait, violations) = results
        assert violations == (0, 0, 0)  # gaps are >= 28 ms here, above both bounds
        assert bounded == exact[: len(bounded)] and len(bounded) >= len(exact)
        assert sum(bounded_wait[: len(exact)]) < 0.8 * sum(exact_wait)  # the proof needs fewer later messages


def test_bound_violations_are_counted_across_resets() -> None:
    sync = LiveSynchronizer(3, max_interval_ns=20 * MS, min_interval_ns=(30 * MS, 0, 0))
    sync.add(0, 1000 * MS, None)
    sync.add(0, 1010 * MS, None)  # 10 ms after its predecessor: below the 30 ms bound
    assert sync.bound_violations == (1, 0, 0)
    sync.add(0, 10 * MS, None)  # a backward jump: the policy restarts, the count stays
    assert sync.clock_resets == 1 and sync.bound_violations == (1, 0, 0)


def test_lag_violations_are_counted_across_resets() -> None:
    sync = LiveSynchronizer(3, max_interval_ns=20 * MS, max_lag_ns=(None, 10 * MS, 10 * MS))
    sync.add(0, 1000 * MS, None)
    sync.add(1, 980 * MS, None)  # 20 ms behind the newest stamp received: later than the 10 ms bound
    assert sync.lag_violations == (0, 1, 0)
    sync.add(0, 10 * MS, None)  # a backward jump: the policy restarts, the count stays
    assert sync.clock_resets == 1 and sync.lag_violations == (0, 1, 0)


def test_every_message_is_accounted_for_across_resets() -> None:
    # Messages queued when the timeline restarts are dropped, and counted: before, they vanished, so
    # a node's diagnostics under-reported what a clock jump cost.
    sync = LiveSynchronizer(3, max_interval_ns=20 * MS)
    fed = [0, 0, 0]
    sets = 0
    for t0, n in ((10_000 * MS, 20), (10_000 * MS, 20), (20_000 * MS, 5)):
        for i in range(n):
            t = t0 + i * 40 * MS
            for stream, offset in ((0, 0), (1, 3 * MS), (2, 5 * MS)):
                sets += len(sync.add(stream, t + offset, None))
                fed[stream] += 1
        sync.add(1, t0 + n * 40 * MS + 3 * MS, None)  # an extra left frame left queued at the jump
        fed[1] += 1
    assert sync.clock_resets == 1
    for stream in range(3):
        assert fed[stream] == sets + sync.dropped[stream] + sync.queued()[stream], stream


def test_gap_stamps_only_pass_header_stamps_on() -> None:
    # Stream 0 runs on its header stamps, stream 1 on receipt time: a starved node receives a backlog in a
    # burst, so receipt-time gaps are no evidence of lost frames and are not handed to the gap estimate.
    sync = LiveSynchronizer(3, max_interval_ns=20 * MS, stamp_sources=("header", "receipt", "auto"))
    assert sync.gap_stamps() == (None, None, None)
    sync.add_message(0, 1_000 * MS, 1_007 * MS, "rgb")
    sync.add_message(1, 1_003 * MS, 1_009 * MS, "left")
    sync.add_message(2, 1_005 * MS, 1_011 * MS, "right")
    assert sync.last_stamps() == (1_000 * MS, 1_009 * MS, 1_005 * MS)
    assert sync.gap_stamps() == (1_000 * MS, None, 1_005 * MS)


def test_a_stream_outside_the_streams_is_a_sync_error_and_changes_nothing() -> None:
    import pytest

    from skillformer_core.errors import SyncError

    sync, clean = LiveSynchronizer(3, max_interval_ns=20 * MS), LiveSynchronizer(3, max_interval_ns=20 * MS)
    sync.add(0, 100 * MS, "rgb")
    clean.add(0, 100 * MS, "rgb")
    for bad in (3, -1, 1.0, True, "1"):
        with pytest.raises(SyncError, match=r"stream must be an integer in \[0, 3\)"):
            sync.add(bad, 101 * MS, "x")
        with pytest.raises(SyncError, match=r"stream must be an integer in \[0, 3\)"):
            sync.add_message(bad, 101 * MS, 101 * MS, "x")
    # Nothing was queued or counted: fed on, it emits exactly what a synchronizer that saw no bad input does.
    feed = [(1, 101, "left"), (2, 102, "right"), (0, 140, "rgb2"), (1, 141, "left2"), (2, 142, "right2"),
            (0, 180, "rgb3"), (1, 181, "left3"), (2, 182, "right3")]
    got = [s.payloads for stream, ms, p in feed for s in sync.add(stream, ms * MS, p)]
    want = [s.payloads for stream, ms, p in feed for s in clean.add(stream, ms * MS, p)]
    assert got == want and got[0] == ("rgb", "left", "right")


def _driver_form_sets(sync: LiveSynchronizer, events, timer_ns: int = 0) -> tuple[list, list[float]]:
    """Feed ``(arrival_ns, stream, stamp_ns)`` as the sync node does (receipt = arrival), with its release
    timer every ``timer_ns`` between arrivals; sets and each one's wait after its newest member (ms)."""
    arrival, sets, waits = {}, [], []

    def take(released, now):
        for s in released:
            sets.append(s.stamps_ns)
            waits.append((now - max(arrival[(i, t)] for i, t in enumerate(s.stamps_ns))) / MS)

    tick = None
    for now, stream, stamp in events:
        while timer_ns and tick is not None and tick < now:
            if sync.waiting:
                take(sync.advance(tick), tick)
            tick += timer_ns
        arrival[(stream, stamp)] = now
        take(sync.add_message(stream, stamp, now, None), now)
        tick = now + timer_ns if tick is None else tick
    return sets, waits


def test_the_node_clock_releases_sets_sooner_and_the_same() -> None:
    events = driver_form_arrivals(1, duration_s=8.0)
    bounds = dict(max_interval_ns=40 * MS, min_interval_ns=(25 * MS, 10 * MS, 10 * MS))
    plain_sets, plain_waits = _driver_form_sets(LiveSynchronizer(3, **bounds), events)
    clocked = LiveSynchronizer(3, max_delay_ns=(15 * MS, 5 * MS, 5 * MS), **bounds)
    assert clocked.clock_release == "on"
    sets, waits = _driver_form_sets(clocked, events, timer_ns=2 * MS)
    assert sets == plain_sets[: len(sets)] and len(sets) >= len(plain_sets) - 1
    assert np.median(waits) < 0.6 * np.median(plain_waits) and max(waits) <= 40 + 15 + 2
    assert clocked.delay_violations == (0, 0, 0)
    assert 3 * MS <= clocked.max_delay_seen_ns[0] <= 12 * MS and clocked.max_delay_seen_ns[1] <= 2 * MS


def test_stamps_on_another_clock_suspend_the_clock_release() -> None:
    """A bag played without use_sim_time: stamps from the recording, receipt on today's clock. The clock
    would prove every set at once; it is suspended instead and the sets are the policy's own."""
    events = driver_form_arrivals(2, duration_s=4.0)
    offset = 3_600 * 1_000 * MS  # replayed an hour after it was recorded
    played = [(now + offset, stream, stamp) for now, stream, stamp in events]
    plain_sets, _ = _driver_form_sets(LiveSynchronizer(3, max_interval_ns=40 * MS), played)
    sync = LiveSynchronizer(3, max_interval_ns=40 * MS, max_delay_ns=(15 * MS, 5 * MS, 5 * MS))
    sets, _ = _driver_form_sets(sync, played, timer_ns=2 * MS)
    assert sets == plain_sets
    assert sync.clock_release.startswith("suspended: rgb's latest message arrived 36000")
    assert all(v > 0 for v in sync.delay_violations)
    assert LiveSynchronizer(3).clock_release == "off"
    assert LiveSynchronizer(3, policy="latest", max_delay_ns=(MS, MS, MS)).clock_release == "off"
