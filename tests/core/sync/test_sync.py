"""ApproximateTimeSynchronizer against a brute-force statement of the policy.

The reference below knows the whole input at once and, set by set, picks the pivot (the newest of the
oldest unused message of every stream) and then, by enumerating *every* combination of one unused
message per stream that contains the pivot, the combination minimising
``newest * (1 + age_penalty) - oldest`` (ties: the older set, then the earliest members). Messages up to
the chosen members are consumed. The online synchronizer decides with partial information, and must
produce exactly the same sets whenever no queue overflows, whatever the interleaving of the streams.
With overflows (small queues) only the structural properties are checked.
"""

from __future__ import annotations

import itertools
import random
import sys
from pathlib import Path

import numpy as np
import pytest

from skillformer_core.errors import SyncError
from skillformer_core.sync.policy import ApproximateTimeSynchronizer, LatestTimeSynchronizer, SyncConfig, SyncedSet

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from driver_forms import driver_form_arrivals  # noqa: E402

MS = 1_000_000


def reference_sets(
    streams: list[list[int]], max_interval_ns: int | None = None, age_penalty: float = 0.0
) -> list[tuple[int, ...]]:
    """Optimal sets by exhaustive search (see the module docstring); stamps strictly increasing."""
    remaining = [list(s) for s in streams]
    out: list[tuple[int, ...]] = []
    factor = 1.0 + age_penalty
    while all(remaining):
        heads = [r[0] for r in remaining]
        pivot = max(range(len(heads)), key=lambda i: (heads[i], i))  # newest head, last index on ties
        oldest = min(range(len(heads)), key=lambda i: (heads[i], i))
        pivot_ns = heads[pivot]
        if max_interval_ns is not None and pivot_ns - heads[oldest] > max_interval_ns:
            remaining[oldest].pop(0)
            continue
        choices = [[pivot_ns] if i == pivot else r for i, r in enumerate(remaining)]
        best_key, best = None, None
        for combo in itertools.product(*choices):
            lo, hi = min(combo), max(combo)
            # Scores relative to the pivot keep the float arithmetic exact for these magnitudes.
            key = ((hi - pivot_ns) * factor - (lo - pivot_ns), lo, combo)
            if best_key is None or key < best_key:
                best_key, best = key, combo
        assert best is not None
        out.append(best)
        for i, member in enumerate(best):
            remaining[i] = [t for t in remaining[i] if t > member]
    return out


def make_streams(rng: random.Random, duration_s: float = 2.0) -> list[list[int]]:
    """RGB 30 Hz with small jitter; two tactile 25 Hz streams stamped late with jitter; random gaps."""
    streams = []
    for rate, lag_ms, jitter_ms in ((30.0, 0.0, 1.0), (25.0, 8.0, 6.0), (25.0, 12.0, 6.0)):
        period_ns = int(1e9 / rate)
        t0 = rng.randrange(0, period_ns)
        stamps, last = [], -1
        for k in range(int(duration_s * rate)):
            if rng.random() < 0.08:
                continue  # dropped frame
            t = t0 + k * period_ns + int((lag_ms + rng.uniform(-jitter_ms, jitter_ms)) * MS)
            if t > last:
                stamps.append(t)
                last = t
        streams.append(stamps)
    return streams


def arrival_order(rng: random.Random, streams: list[list[int]], latency_ms: float = 30.0) -> list[tuple[int, int]]:
    """(stream, stamp) in a random arrival interleaving that keeps each stream's own order."""
    events = []
    for i, stamps in enumerate(streams):
        arrive = 0.0
        for t in stamps:
            arrive = max(arrive, t + rng.uniform(0.0, latency_ms) * MS)  # per-stream FIFO
            events.append((arrive, i, t))
    events.sort()
    return [(i, t) for _, i, t in events]


def run(sync: ApproximateTimeSynchronizer, events: list[tuple[int, int]]) -> list[SyncedSet]:
    out: list[SyncedSet] = []
    for i, t in events:
        out.extend(sync.add(i, t, (i, t)))
    out.extend(sync.flush())
    return out


def check_structure(sets: list[SyncedSet], total: int, sync: ApproximateTimeSynchronizer,
                    max_interval_ns: int | None = None) -> None:
    used = [p for s in sets for p in s.payloads]
    assert len(used) == len(set(used)), "a message was used twice"
    for s in sets:
        assert tuple(p[1] for p in s.payloads) == s.stamps_ns
        assert [p[0] for p in s.payloads] == list(range(sync.num_streams))
        if max_interval_ns is not None:
            assert s.spread_ns <= max_interval_ns
    for a, b in zip(sets, sets[1:]):
        assert all(x < y for x, y in zip(a.stamps_ns, b.stamps_ns)), f"sets cross: {a.stamps_ns} {b.stamps_ns}"
    assert len(sets) * sync.num_streams + sum(sync.dropped) == total
    assert sync.queued() == (0,) * sync.num_streams


@pytest.mark.parametrize("seed", range(25))
def test_matches_brute_force_optimum_for_any_interleaving(seed: int) -> None:
    rng = random.Random(seed)
    streams = make_streams(rng)
    expected = reference_sets(streams)
    assert len(expected) > 20
    for _ in range(3):  # the same stamps in different arrival interleavings
        sync = ApproximateTimeSynchronizer(3, queue_size=10_000)
        sets = run(sync, arrival_order(rng, streams))
        assert [s.stamps_ns for s in sets] == expected
        check_structure(sets, sum(map(len, streams)), sync)


@pytest.mark.parametrize("seed", range(10))
def test_slop_and_age_penalty_match_reference(seed: int) -> None:
    rng = random.Random(100 + seed)
    streams = make_streams(rng)
    slop = rng.choice([8, 12, 20]) * MS
    penalty = rng.choice([0.0, 0.1, 1.0])
    sync = ApproximateTimeSynchronizer(3, queue_size=10_000, max_interval_ns=slop, age_penalty=penalty)
    sets = run(sync, arrival_order(rng, streams))
    assert [s.stamps_ns for s in sets] == reference_sets(streams, slop, penalty)
    check_structure(sets, sum(map(len, streams)), sync, slop)


def test_out_of_order_messages_are_dropped_and_counted() -> None:
    rng = random.Random(7)
    streams = make_streams(rng)
    events = arrival_order(rng, streams)
    # Swap some neighbouring messages of the same stream: the later-stamped one now arrives first.
    swapped = 0
    for k in range(len(events) - 1, 0, -1):
        i, _ = events[k]
        j = next((j for j in range(k - 1, -1, -1) if events[j][0] == i), None)
        if j is not None and rng.random() < 0.1:
            events[j], events[k] = events[k], events[j]
            swapped += 1
    assert swapped > 3
    # What the synchronizer must see: per stream, the messages newer than all before them.
    accepted: list[list[int]] = [[] for _ in streams]
    rejected = [0] * len(streams)
    for i, t in events:
        if accepted[i] and t <= accepted[i][-1]:
            rejected[i] += 1
        else:
            accepted[i].append(t)
    drops: list[tuple[int, int]] = []
    sync = ApproximateTimeSynchronizer(3, queue_size=10_000, on_drop=lambda s, t, p: drops.append((s, t)))
    sets = run(sync, events)
    assert [s.stamps_ns for s in sets] == reference_sets(accepted)
    assert sync.stats()["out_of_order"] == rejected
    check_structure(sets, len(events), sync)
    used = {(i, t) for s in sets for i, t in enumerate(s.stamps_ns)}
    assert len(drops) == sum(sync.dropped)
    assert not used & set(drops)


def test_duplicate_stamp_in_a_stream_is_out_of_order() -> None:
    sync = ApproximateTimeSynchronizer(2)
    sync.add(0, 100, "a")
    sync.add(0, 100, "dup")
    assert sync.stats()["out_of_order"] == [1, 0]
    assert sync.dropped == (1, 0)


@pytest.mark.parametrize("seed", range(10))
def test_small_queues_keep_the_structural_guarantees(seed: int) -> None:
    rng = random.Random(200 + seed)
    streams = make_streams(rng)
    # Long latency on stream 0 makes the others pile up and overflow.
    events = arrival_order(rng, streams, latency_ms=rng.choice([50.0, 200.0]))
    slop = rng.choice([None, 15 * MS])
    drops: list[tuple[int, int, object]] = []
    sync = ApproximateTimeSynchronizer(
        3, queue_size=rng.choice([1, 2, 3, 5]), max_interval_ns=slop, on_drop=lambda *a: drops.append(a)
    )
    sets = run(sync, events)
    check_structure(sets, len(events), sync, slop)
    assert len(drops) == sum(sync.dropped)
    assert {d[2] for d in drops}.isdisjoint({p for s in sets for p in s.payloads})
    assert len(sets) > 0


def test_queue_overflow_drops_oldest_and_is_counted() -> None:
    sync = ApproximateTimeSynchronizer(2, queue_size=3)
    for k in range(5):
        assert sync.add(0, k * 10 * MS, k) == []
    assert sync.stats()["queue_overflow"] == [2, 0]
    assert sync.queued() == (3, 0)
    sets = sync.add(1, 40 * MS, "b")
    sets += sync.flush()
    # The overflowed stream may not be the pivot: stream 1's message becomes it and pairs with 40 ms.
    assert [s.stamps_ns for s in sets] == [(40 * MS, 40 * MS)]
    assert sync.dropped == (4, 0)


def test_lower_bounds_emit_earlier_and_same_sets() -> None:
    rng = random.Random(11)
    streams = make_streams(rng, duration_s=3.0)
    events = arrival_order(rng, streams)
    bounds = [min(b - a for a, b in zip(s, s[1:])) for s in streams]  # true lower bounds

    def emission_positions(sync: ApproximateTimeSynchronizer) -> tuple[list[SyncedSet], list[int]]:
        sets, positions = [], []
        for k, (i, t) in enumerate(events):
            new = sync.add(i, t, (i, t))
            sets.extend(new)
            positions.extend([k] * len(new))
        tail = sync.flush()
        return sets + tail, positions + [len(events)] * len(tail)

    plain_sets, plain_pos = emission_positions(ApproximateTimeSynchronizer(3, queue_size=10_000))
    bound_sets, bound_pos = emission_positions(
        ApproximateTimeSynchronizer(3, queue_size=10_000, min_interval_ns=bounds)
    )
    assert [s.stamps_ns for s in bound_sets] == [s.stamps_ns for s in plain_sets]
    assert all(b <= p for b, p in zip(bound_pos, plain_pos))
    assert sum(bound_pos) < sum(plain_pos)


def test_bound_violation_is_counted_not_fatal() -> None:
    sync = ApproximateTimeSynchronizer(2, min_interval_ns=[30 * MS, 0])
    sync.add(0, 0, None)
    sync.add(0, 10 * MS, None)
    assert sync.stats()["bound_violations"] == [1, 0]


def test_simple_pairs_and_set_properties() -> None:
    sync = ApproximateTimeSynchronizer(2)
    out = []
    for t in (0, 33, 66, 100):
        out += sync.add(0, t * MS, f"a{t}")
    for t in (5, 40, 70, 95):
        out += sync.add(1, t * MS, f"b{t}")
    out += sync.flush()
    assert [s.payloads for s in out] == [("a0", "b5"), ("a33", "b40"), ("a66", "b70"), ("a100", "b95")]
    assert out[0].spread_ns == 5 * MS and out[0].stamp_ns == 5 * MS
    assert out[3].stamp_ns == 100 * MS
    assert sync.dropped == (0, 0)


def test_on_drop_runs_after_state_update() -> None:
    seen: list[tuple[int, tuple[int, ...]]] = []
    sync: ApproximateTimeSynchronizer

    def on_drop(stream: int, stamp_ns: int, payload: object) -> None:
        seen.append((stream, sync.dropped))
        sync.stats()  # the state is consistent and usable from the callback

    sync = ApproximateTimeSynchronizer(2, max_interval_ns=1 * MS, on_drop=on_drop)
    sync.add(0, 0, "old")
    sync.add(0, 10 * MS, "mid")
    out = sync.add(1, 10 * MS, "b")  # 0 ms is too far from 10 ms: dropped, then (10, 10) emitted
    assert [s.payloads for s in out] == [("mid", "b")]
    assert seen == [(0, (1, 0))]


def test_reset_clears_everything() -> None:
    sync = ApproximateTimeSynchronizer(2)
    sync.add(0, 5, "x")
    sync.add(0, 4, "y")
    sync.reset()
    assert sync.dropped == (0, 0) and sync.queued() == (0, 0) and sync.emitted == 0
    sync.add(0, 1, "x")  # older than before the reset: accepted again
    assert sync.queued() == (1, 0)


def test_numpy_integer_inputs() -> None:
    sync = ApproximateTimeSynchronizer(2)
    sync.add(np.int64(0), np.int64(10), "a")
    out = sync.add(1, np.int64(12), "b") + sync.flush()
    assert out[0].stamps_ns == (10, 12) and type(out[0].stamps_ns[0]) is int


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"num_streams": 1}, "num_streams"),
        ({"num_streams": 2, "queue_size": 0}, "queue_size"),
        ({"num_streams": 2, "max_interval_ns": -1}, "max_interval_ns"),
        ({"num_streams": 2, "age_penalty": -0.5}, "age_penalty"),
        ({"num_streams": 2, "age_penalty": float("nan")}, "age_penalty"),
        ({"num_streams": 2, "min_interval_ns": [0]}, "min_interval_ns"),
        ({"num_streams": 2, "min_interval_ns": [0, -3]}, "min_interval_ns[1]"),
    ],
)
def test_invalid_config_names_field(kwargs: dict, field: str) -> None:
    with pytest.raises(SyncError, match=field.replace("[", r"\[").replace("]", r"\]")):
        ApproximateTimeSynchronizer(**kwargs)


def test_invalid_input_is_rejected() -> None:
    sync = ApproximateTimeSynchronizer(3)
    with pytest.raises(SyncError, match="stream"):
        sync.add(3, 0, None)
    with pytest.raises(SyncError, match="stamp_ns"):
        sync.add(0, 1.5, None)


def test_config_make_builds_equivalent_synchronizer() -> None:
    config = SyncConfig(queue_size=4, max_interval_ns=20 * MS, age_penalty=0.5, min_interval_ns=(1, 2))
    sync = config.make(2)
    assert sync.config == config and sync.num_streams == 2


@pytest.mark.parametrize("seed", range(10))
def test_equal_stamps_match_reference(seed: int) -> None:
    """Stamps on a coarse grid make ties between streams and between candidate sets common."""
    rng = random.Random(300 + seed)
    grid = 5 * MS
    streams = []
    for stamps in make_streams(rng):
        snapped = sorted({round(t / grid) * grid for t in stamps})
        streams.append(snapped)
    sync = ApproximateTimeSynchronizer(3, queue_size=10_000)
    sets = run(sync, arrival_order(rng, streams))
    assert [s.stamps_ns for s in sets] == reference_sets(streams)


def test_overflowed_stream_cannot_be_pivot_until_cleared() -> None:
    """C++ semantics: after A overflows, heads whose newest is A drop the oldest head instead."""
    sync = ApproximateTimeSynchronizer(2, queue_size=2)
    out = []
    for stream, t in ((0, 0), (0, 10), (0, 20), (1, 1), (1, 9), (1, 19)):
        out += sync.add(stream, t * MS, t)
    out += sync.flush()
    # A0 overflowed; B1 and B9 are dropped because A (overflowed) would be the pivot; B19 pivots.
    assert [s.payloads for s in out] == [(20, 19)]
    assert sync.dropped == (2, 2)


# ----------------------------------------------------------------------------- the "latest" policy


def test_latest_emits_when_the_last_stream_arrives_with_the_newest_frames() -> None:
    sync = LatestTimeSynchronizer(3, max_interval_ns=40 * MS)
    assert sync.add(0, 100 * MS, "rgb0") == []
    assert sync.add(0, 133 * MS, "rgb1") == []  # supersedes rgb0 (dropped)
    assert sync.add(1, 110 * MS, "l0") == []
    (out,) = sync.add(2, 120 * MS, "r0")  # the row is complete: out at once, no later message needed
    assert out.stamps_ns == (133 * MS, 110 * MS, 120 * MS) and out.payloads == ("rgb1", "l0", "r0")
    assert sync.dropped == (1, 0, 0) and sync.queued() == (0, 0, 0) and sync.emitted == 1
    # Nothing is reused: the next set needs a new frame on every stream.
    assert sync.add(0, 166 * MS, "rgb2") == [] and sync.add(1, 150 * MS, "l1") == []
    assert [s.payloads for s in sync.add(2, 160 * MS, "r1")] == [("rgb2", "l1", "r1")]


def test_latest_slop_drops_the_member_no_future_set_can_use() -> None:
    sync = LatestTimeSynchronizer(3, max_interval_ns=40 * MS)
    sync.add(1, 100 * MS, "l0")
    sync.add(2, 110 * MS, "r0")
    assert sync.add(0, 150 * MS, "rgb0") == []  # spread 50 > 40: l0 is hopeless and dropped
    assert sync.dropped == (0, 1, 0) and sync.queued() == (1, 0, 1)
    (out,) = sync.add(1, 140 * MS, "l1")
    assert out.payloads == ("rgb0", "l1", "r0") and out.spread_ns == 40 * MS


@pytest.mark.parametrize("seed", range(10))
def test_latest_structure_and_no_waiting_for_any_interleaving(seed: int) -> None:
    rng = random.Random(seed)
    streams = make_streams(rng)
    events = arrival_order(rng, streams)
    sync = LatestTimeSynchronizer(3, max_interval_ns=60 * MS)
    sets, complete_at = [], []
    for k, (i, t) in enumerate(events):
        out = sync.add(i, t, (i, t))
        sets += out
        complete_at += [k] * len(out)
    sets += sync.flush()
    check_structure(sets, sum(len(s) for s in streams), sync, max_interval_ns=60 * MS)
    for s, k in zip(sets, complete_at):
        # Released by the arrival of one of its own members (zero policy wait) ...
        assert events[k] in [(j, t) for j, t in enumerate(s.stamps_ns)]
        # ... and every member was the newest of its stream when the set went out.
        for j, t in enumerate(s.stamps_ns):
            assert not any(jj == j and tt > t for jj, tt in events[:k + 1])
    assert len(sets) >= 0.8 * min(len(x) for x in streams)


def test_latest_counts_out_of_order_and_bound_violations() -> None:
    sync = LatestTimeSynchronizer(2, min_interval_ns=(30 * MS, 0), on_drop=lambda *a: dropped.append(a))
    dropped: list = []
    sync.add(0, 100 * MS, "a")
    sync.add(0, 90 * MS, "late")  # older than the last accepted on its stream: dropped
    sync.add(0, 110 * MS, "b")  # 10 ms after "a": a bound violation (kept); "a" is superseded
    stats = sync.stats()
    assert stats["out_of_order"] == [1, 0] and stats["bound_violations"] == [1, 0]
    assert sorted(d[2] for d in dropped) == ["a", "late"]
    assert sync.flush() == [] and sync.dropped == (3, 0)


def test_config_selects_the_policy() -> None:
    assert isinstance(SyncConfig(policy="latest").make(3), LatestTimeSynchronizer)
    assert isinstance(SyncConfig().make(3), ApproximateTimeSynchronizer)
    with pytest.raises(SyncError, match="policy must be one of"):
        SyncConfig(policy="nearest")


# ----------------------------------------------------------------------------- lag bounds (issue #16)


def true_lag_bounds(events: list[tuple[int, int]], num_streams: int = 3) -> list[int]:
    """Per stream, the smallest valid ``max_lag_ns`` for this arrival order: how far behind the newest
    stamp already received its messages arrived."""
    newest: int | None = None
    lags = [0] * num_streams
    for i, t in events:
        if newest is not None:
            lags[i] = max(lags[i], newest - t)
        newest = t if newest is None else max(newest, t)
    return lags


@pytest.mark.parametrize("seed", range(10))
def test_lag_bounds_emit_the_same_sets_sooner(seed: int) -> None:
    rng = random.Random(400 + seed)
    streams = make_streams(rng)
    events = arrival_order(rng, streams)
    lags = true_lag_bounds(events)

    def emission_positions(sync: ApproximateTimeSynchronizer) -> tuple[list[tuple[int, ...]], list[int]]:
        sets, positions = [], []
        for k, (i, t) in enumerate(events):
            new = sync.add(i, t, (i, t))
            sets += [s.stamps_ns for s in new]
            positions += [k] * len(new)
        tail = sync.flush()
        return sets + [s.stamps_ns for s in tail], positions + [len(events)] * len(tail)

    plain, plain_at = emission_positions(ApproximateTimeSynchronizer(3, queue_size=10_000))
    bounded_sync = ApproximateTimeSynchronizer(3, queue_size=10_000, max_lag_ns=lags)
    bounded, bounded_at = emission_positions(bounded_sync)
    assert plain == reference_sets(streams) and bounded == plain  # a valid bound changes no set ...
    assert all(b <= p for b, p in zip(bounded_at, plain_at))  # ... only how soon each goes out
    assert sum(bounded_at) < sum(plain_at)
    assert bounded_sync.stats()["lag_violations"] == [0, 0, 0]


def test_lag_violation_is_counted_not_fatal() -> None:
    sync = ApproximateTimeSynchronizer(2, max_lag_ns=[None, 5 * MS])
    sync.add(0, 100 * MS, "a")
    sync.add(1, 90 * MS, "late")  # 10 ms behind the newest stamp received: later than its 5 ms bound
    sync.add(0, 80 * MS, "old")  # stream 0 has no bound (and this one is out of order on its stream)
    assert sync.stats()["lag_violations"] == [0, 1]
    assert sync.stats()["out_of_order"] == [1, 0]
    assert [s.payloads for s in sync.add(1, 101 * MS, "b") + sync.flush()] == [("a", "b")]


def test_invalid_lag_bounds_name_the_field() -> None:
    with pytest.raises(SyncError, match=r"max_lag_ns\[1\]"):
        ApproximateTimeSynchronizer(2, max_lag_ns=[0, -1])
    with pytest.raises(SyncError, match="max_lag_ns has 1 entries"):
        ApproximateTimeSynchronizer(2, max_lag_ns=[0])


def _replay_driver_form(events: list[tuple[int, int, int]], **options) -> tuple[list[tuple[int, ...]], list[float]]:
    """Sets and, per set, its hold-back: arrival of the message that released it - arrival of its newest member (ms)."""
    sync = ApproximateTimeSynchronizer(3, max_interval_ns=40 * MS, **options)
    arrival: dict[tuple[int, int], int] = {}
    sets, holds = [], []
    for now, stream, stamp in events:
        arrival[(stream, stamp)] = now
        for s in sync.add(stream, stamp, None):
            sets.append(s.stamps_ns)
            holds.append((now - max(arrival[(i, t)] for i, t in enumerate(s.stamps_ns))) / MS)
    return sets, holds


@pytest.mark.parametrize("seed", range(6))
def test_driver_form_is_never_held_back_beyond_a_period_and_the_jitter(seed: int) -> None:
    """Issue #16: camera 30 Hz stamped at capture, GelSight 25 Hz stamped at publish time 5-28 ms after
    capture, 2% of tactile frames lost. When the oldest member's stream has lost its next frame, the
    exact policy waits for the frame after that (up to 84 ms here before the lag bounds); with valid
    bounds no set waits longer than the slowest stream's period plus the jitter, and the sets are the
    same."""
    events = driver_form_arrivals(seed)  # camera frames arrive 3-12 ms after capture, tactile 0.5-2 ms after publish
    lags = true_lag_bounds([(i, t) for _, i, t in events])
    assert lags[0] <= 12 * MS and max(lags[1:]) <= 2 * MS  # so these bounds are valid:
    bounds = dict(min_interval_ns=(25 * MS, 10 * MS, 10 * MS), max_lag_ns=(15 * MS, 5 * MS, 5 * MS))
    exact, _ = _replay_driver_form(events)
    bounded, holds = _replay_driver_form(events, **bounds)
    assert bounded == exact[: len(bounded)] and len(bounded) >= len(exact)
    slowest_period_ms, jitter_ms = 40.0, 28.0 - 5.0
    assert max(holds) <= slowest_period_ms + jitter_ms


@pytest.mark.parametrize("phases_ms", [(0.0, 0.0), (0.0, 10.0), (0.0, 20.0), (0.0, 30.0)])
def test_driver_form_rate_with_an_age_penalty(phases_ms: tuple[float, float]) -> None:
    """The minimal-spread sets lose tactile frames when the two sensors capture out of phase (about 1 in
    5 at half a period: the pivot's best partner is often the other sensor's *next* frame, and the
    skipped one can join no later set); an age penalty of 5 keeps >= 95% of the slowest stream's frames
    at every phase. In phase, the default keeps >= 95% as well."""
    for seed in range(3):
        events = driver_form_arrivals(seed, tactile_phases_ms=phases_ms)
        slowest = min(sum(1 for _, i, _ in events if i == s) for s in (1, 2))
        bounds = dict(min_interval_ns=(25 * MS, 10 * MS, 10 * MS), max_lag_ns=(15 * MS, 5 * MS, 5 * MS))
        sets, holds = _replay_driver_form(events, age_penalty=5.0, **bounds)
        assert len(sets) >= 0.95 * slowest
        assert max(holds) <= 40.0 + 23.0
        if phases_ms == (0.0, 0.0):
            assert len(_replay_driver_form(events, **bounds)[0]) >= 0.95 * slowest


def _replay_with_clock(events: list[tuple[int, int, int]], period_ns: int = MS,
                       **options) -> tuple[list[tuple[int, ...]], list[float]]:
    """Like :func:`_replay_driver_form`, with every arrival a clock reading and a timer every ``period_ns``
    between arrivals while a set waits (the sync node's release timer)."""
    sync = ApproximateTimeSynchronizer(3, max_interval_ns=40 * MS, **options)
    arrival: dict[tuple[int, int], int] = {}
    sets, holds = [], []

    def take(released: list[SyncedSet], now: int) -> None:
        for s in released:
            sets.append(s.stamps_ns)
            holds.append((now - max(arrival[(i, t)] for i, t in enumerate(s.stamps_ns))) / MS)

    tick = None
    for now, stream, stamp in events:
        while tick is not None and tick < now:
            if sync.waiting:
                take(sync.advance(tick), tick)
            tick += period_ns
        arrival[(stream, stamp)] = now
        take(sync.advance(now), now)
        take(sync.add(stream, stamp, None), now)
        tick = now + period_ns if tick is None else tick
    return sets, holds


@pytest.mark.parametrize("seed", range(6))
def test_the_clock_releases_the_same_sets_within_the_slop_and_the_delay(seed: int) -> None:
    """Issue #16's driver form with receipt delay bounds: the clock proves a set optimal once no better
    partner can still arrive, so no set waits longer than the slop plus the largest delay bound (plus
    one timer period) after its newest member, whatever the next message does; the sets are the exact
    policy's."""
    events = driver_form_arrivals(seed)  # camera frames arrive 3-12 ms after capture, tactile 0.5-2 ms after publish
    assert all(now - stamp <= (12 if s == 0 else 2) * MS for now, s, stamp in events)  # so 15/5 ms are valid
    exact, _ = _replay_driver_form(events)
    bounds = dict(min_interval_ns=(25 * MS, 10 * MS, 10 * MS), max_lag_ns=(15 * MS, 5 * MS, 5 * MS))
    bounded, bounded_holds = _replay_driver_form(events, **bounds)
    clocked, holds = _replay_with_clock(events, max_delay_ns=(15 * MS, 5 * MS, 5 * MS), **bounds)
    assert clocked == exact[: len(clocked)] and len(clocked) >= len(exact)
    assert max(holds) <= 40.0 + 15.0 + 1.0
    assert np.median(holds) < 0.6 * np.median(bounded_holds)  # sooner than with the stamp bounds alone


def test_advance_proves_nothing_without_delay_bounds_and_only_moves_forward() -> None:
    plain = ApproximateTimeSynchronizer(2)
    plain.add(0, 100 * MS, "a")
    plain.add(1, 101 * MS, "b")
    assert plain.waiting and plain.advance(10_000 * MS) == [] and plain.waiting
    sync = ApproximateTimeSynchronizer(2, max_delay_ns=(5 * MS, 5 * MS))
    assert sync.advance(50 * MS) == [] and not sync.waiting  # nothing queued: nothing to prove
    sync.add(0, 100 * MS, "a")
    sync.add(1, 103 * MS, "b")  # waits: stream 0 may still send a frame stamped in (100, 106] ms
    assert sync.waiting
    assert sync.advance(108 * MS) == []  # a frame stamped 103-106 ms can still arrive
    assert sync.advance(100 * MS) == []  # an older reading is ignored
    released = sync.advance(112 * MS)  # anything not received yet is stamped after 107 ms: none is better
    assert [s.payloads for s in released] == [("a", "b")] and not sync.waiting
    with pytest.raises(SyncError, match="now_ns must be an integer"):
        sync.advance(1.5)


def test_a_message_later_than_its_delay_bound_is_counted() -> None:
    sync = ApproximateTimeSynchronizer(2, max_delay_ns=(None, 5 * MS))
    sync.advance(100 * MS)
    sync.add(1, 90 * MS, "late")  # received at >= 100 ms, 10 ms after its stamp: its bound is 5 ms
    sync.add(0, 80 * MS, "unbounded")
    assert sync.stats()["delay_violations"] == [0, 1]
    sync.reset()
    assert sync.stats()["delay_violations"] == [0, 0] and sync.advance(0) == []


def test_latest_never_waits_for_the_clock() -> None:
    sync = LatestTimeSynchronizer(2)
    sync.add(0, 100 * MS, "a")
    assert sync.advance(10_000 * MS) == [] and sync.waiting is False
    assert [s.payloads for s in sync.add(1, 101 * MS, "b")] == [("a", "b")]
