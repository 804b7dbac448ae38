"""Approximate-time synchronization of N message streams (the policy of C++ ROS message_filters).

The offline exporter and the live sync node both feed this one class in arrival order, so the sets a
model is trained on and the sets it sees on the robot are formed by the same rule.

Policy (as C++ ``message_filters::sync_policies::ApproximateTime``; this is an independent
implementation of that algorithm, checked against a brute-force reference in the tests):

* Each stream's messages are considered in stamp order. The *heads* are the oldest unused message of
  every stream. When every stream has a head, the newest head is the **pivot**: the next emitted set
  contains it. Among all sets of one unused message per stream that contain the pivot, the emitted one
  minimises ``(newest - candidate_newest) * (1 + age_penalty)`` against ``(oldest - candidate_oldest)``
  (with ``age_penalty = 0``: the smallest spread; ties go to the older set). The search sweeps the
  window start forward by discarding the oldest head until the pivot itself is oldest, or until no
  future message can beat the best candidate. Two kinds of bound let that proof use messages that have
  not arrived yet: ``min_interval_ns`` (a stream's next stamp is at least its last + the bound) and
  ``max_lag_ns`` (a stream's message arrives before any message stamped more than the bound after it,
  so once a message stamped T has arrived, the stream's next stamp is at least T - the bound). The
  proof is retried on every arrival while a candidate waits: any message can raise the newest stamp
  seen, and with it what the lag bounds promise. Without the lag bound a candidate whose oldest
  member's stream then dropped a frame waits for that stream's frame after next (two periods and its
  jitter); with it the wait ends once the other streams run the bound past the missing frame.
  ``max_delay_ns`` is the same promise against the receiver's clock (a stream's message arrives at most
  the bound after its own stamp, on the stamps' clock): with it, :meth:`ApproximateTimeSynchronizer.advance`
  (the clock reads ``now``) proves the candidate on time alone, so a set goes out once the clock has
  passed the bound, not when the next message of some stream happens to arrive.
* Every message is used at most once. Messages older than an emitted member of their stream (on that
  stream) are dropped, so per stream the members of successive sets are strictly increasing ("sets do
  not cross"). Note that, as in C++, two successive sets may still overlap as time intervals.
* With ``max_interval_ns`` (the slop), a pivot is only taken when the heads fit into it; otherwise the
  oldest head is dropped. Every emitted set has ``spread_ns <= max_interval_ns``.
* ``queue_size`` bounds the unused messages kept per stream; on overflow the oldest is dropped, the
  search restarts, and that stream may not provide the pivot until a set has been formed without it
  (so a set is never built around a pivot whose better partners were thrown away).
* The output depends only on the per-stream stamp sequences, not on how streams interleave in
  arrival, as long as no queue overflows.

Out-of-order input (this implementation's choice; C++ only warns): a message whose stamp is not newer
than the last stamp accepted on its stream is dropped and counted (``out_of_order``), so each stream
the algorithm sees is strictly increasing. A message arriving sooner than ``min_interval_ns`` after its
predecessor is kept but counted in ``bound_violations``, a message stamped more than ``max_lag_ns``
before the newest stamp already received is kept but counted in ``lag_violations``, and one stamped more
than ``max_delay_ns`` before the clock last given to ``advance`` in ``delay_violations`` (a set emitted
early on the strength of a bound may then not be optimal). While every bound holds, the sets are exactly
those of the policy without bounds; the bounds only decide how soon each goes out.

Every message that is never part of an emitted set is reported exactly once to
``on_drop(stream, stamp_ns, payload)``, called after the synchronizer's state is consistent (so the
callback may inspect it). The class holds no lock and starts no thread; callers serialize access.
Cost: amortised O(N) per message for N streams (a message is examined a bounded number of times).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from ..errors import SyncError

__all__ = ["SyncedSet", "SyncConfig", "SYNC_POLICIES", "ApproximateTimeSynchronizer", "LatestTimeSynchronizer",
           "check_stream"]

#: "approximate": ApproximateTime (the default; the sets training was exported with); "latest":
#: :class:`LatestTimeSynchronizer` (no waiting, larger spread, depends on arrival order).
SYNC_POLICIES = ("approximate", "latest")

DropCallback = Callable[[int, int, Any], None]


@dataclass(frozen=True)
class SyncedSet:
    """One synchronized set: one message per stream, in stream order."""

    stamps_ns: tuple[int, ...]
    payloads: tuple[Any, ...]

    @property
    def spread_ns(self) -> int:
        """Newest minus oldest member stamp."""
        return max(self.stamps_ns) - min(self.stamps_ns)

    @property
    def stamp_ns(self) -> int:
        """The set stamp: its newest member (the tick stamp)."""
        return max(self.stamps_ns)


def check_stream(stream: Any, num_streams: int) -> int:
    """``stream`` as an index into ``[0, num_streams)``; SyncError for anything else (bools included)."""
    if isinstance(stream, bool) or not isinstance(stream, numbers.Integral) or not 0 <= stream < num_streams:
        raise SyncError(f"stream must be an integer in [0, {num_streams}), got {stream!r}")
    return int(stream)


def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise SyncError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class SyncConfig:
    """Options of :class:`ApproximateTimeSynchronizer` (e.g. loaded from YAML); an invalid option raises
    SyncError."""

    #: unused messages kept per stream before the oldest is dropped
    queue_size: int = 30
    #: slop: sets whose spread exceeds this are never emitted (None: unbounded)
    max_interval_ns: int | None = None
    #: >= 0; favours older candidate sets (lower latency) at the cost of spread
    age_penalty: float = 0.0
    #: per stream, a lower bound on the stamp gap between consecutive messages (None: 0 for all)
    min_interval_ns: tuple[int, ...] | None = None
    #: per stream, how late its messages may arrive: each arrives before any message (of any stream)
    #: stamped more than this after it (None: no bound for any stream; an entry of None: none for it)
    max_lag_ns: tuple[int | None, ...] | None = None
    #: per stream, how long after its own stamp a message arrives at most, on the clock ``advance`` is
    #: given (the stamps' clock): None, or an entry of None, is no bound (``advance`` then proves nothing)
    max_delay_ns: tuple[int | None, ...] | None = None
    #: one of SYNC_POLICIES
    policy: str = "approximate"

    def __post_init__(self) -> None:
        if self.policy not in SYNC_POLICIES:
            raise SyncError(f"policy must be one of {', '.join(SYNC_POLICIES)}, got {self.policy!r}")
        object.__setattr__(self, "queue_size", _check_int("queue_size", self.queue_size, 1))
        if self.max_interval_ns is not None:
            object.__setattr__(self, "max_interval_ns", _check_int("max_interval_ns", self.max_interval_ns, 0))
        if (
            isinstance(self.age_penalty, bool)
            or not isinstance(self.age_penalty, (int, float))
            or not math.isfinite(self.age_penalty)
            or self.age_penalty < 0
        ):
            raise SyncError(f"age_penalty must be a finite number >= 0, got {self.age_penalty!r}")
        if self.min_interval_ns is not None:
            bounds = tuple(_check_int(f"min_interval_ns[{i}]", b, 0) for i, b in enumerate(self.min_interval_ns))
            object.__setattr__(self, "min_interval_ns", bounds)
        if self.max_lag_ns is not None:
            lags = tuple(None if b is None else _check_int(f"max_lag_ns[{i}]", b, 0) for i, b in enumerate(self.max_lag_ns))
            object.__setattr__(self, "max_lag_ns", lags)
        if self.max_delay_ns is not None:
            delays = tuple(None if b is None else _check_int(f"max_delay_ns[{i}]", b, 0)
                           for i, b in enumerate(self.max_delay_ns))
            object.__setattr__(self, "max_delay_ns", delays)

    def make(self, num_streams: int, on_drop: DropCallback | None = None) -> "ApproximateTimeSynchronizer | LatestTimeSynchronizer":
        if self.policy == "latest":
            return LatestTimeSynchronizer(num_streams, max_interval_ns=self.max_interval_ns,
                                          min_interval_ns=self.min_interval_ns, on_drop=on_drop)
        return ApproximateTimeSynchronizer(
            num_streams,
            queue_size=self.queue_size,
            max_interval_ns=self.max_interval_ns,
            age_penalty=self.age_penalty,
            min_interval_ns=self.min_interval_ns,
            max_lag_ns=self.max_lag_ns,
            max_delay_ns=self.max_delay_ns,
            on_drop=on_drop,
        )


class _SyncCounters:
    """The per-stream counters and their read-outs shared by both policies (diagnostics, export record)."""

    num_streams: int
    _dropped: list[int]
    _out_of_order: list[int]
    _overflow_drops: list[int]
    _bound_violations: list[int]
    _lag_violations: list[int]
    _delay_violations: list[int]
    _received: list[int]
    _emitted: int

    def _zero_counters(self) -> None:
        n = self.num_streams
        self._dropped = [0] * n
        self._out_of_order = [0] * n
        self._overflow_drops = [0] * n
        self._bound_violations = [0] * n
        self._lag_violations = [0] * n
        self._delay_violations = [0] * n
        self._received = [0] * n
        self._emitted = 0

    @property
    def dropped(self) -> tuple[int, ...]:
        """Per stream, messages never used in a set (every cause)."""
        return tuple(self._dropped)

    @property
    def emitted(self) -> int:
        return self._emitted

    def queued(self) -> tuple[int, ...]:  # pragma: no cover - each policy defines it
        raise NotImplementedError

    def stats(self) -> dict[str, Any]:
        """Counters for logs, diagnostics and the exported episode's ``sync`` record."""
        return {
            "emitted": self._emitted,
            "received": list(self._received),
            "dropped": list(self._dropped),
            "out_of_order": list(self._out_of_order),
            "queue_overflow": list(self._overflow_drops),
            "bound_violations": list(self._bound_violations),
            "lag_violations": list(self._lag_violations),
            "delay_violations": list(self._delay_violations),
            "queued": list(self.queued()),
        }


class ApproximateTimeSynchronizer(_SyncCounters):
    """Pure approximate-time synchronizer; see the module docstring for the policy."""

    def __init__(
        self,
        num_streams: int,
        queue_size: int = 30,
        max_interval_ns: int | None = None,
        age_penalty: float = 0.0,
        min_interval_ns: Sequence[int] | None = None,
        on_drop: DropCallback | None = None,
        max_lag_ns: Sequence[int | None] | None = None,
        max_delay_ns: Sequence[int | None] | None = None,
    ) -> None:
        num_streams = _check_int("num_streams", num_streams, 2)
        config = SyncConfig(
            queue_size=queue_size,
            max_interval_ns=max_interval_ns,
            age_penalty=age_penalty,
            min_interval_ns=None if min_interval_ns is None else tuple(min_interval_ns),
            max_lag_ns=None if max_lag_ns is None else tuple(max_lag_ns),
            max_delay_ns=None if max_delay_ns is None else tuple(max_delay_ns),
        )
        for name in ("min_interval_ns", "max_lag_ns", "max_delay_ns"):
            bounds = getattr(config, name)
            if bounds is not None and len(bounds) != num_streams:
                raise SyncError(f"{name} has {len(bounds)} entries for {num_streams} streams")
        self.config = config
        self.num_streams = num_streams
        self._queue_size = config.queue_size
        self._max_interval = config.max_interval_ns
        self._age_factor = 1.0 + float(config.age_penalty)
        self._lower_bounds = list(config.min_interval_ns or (0,) * num_streams)
        self._lags = list(config.max_lag_ns or (None,) * num_streams)
        self._delays = list(config.max_delay_ns or (None,) * num_streams)
        self._on_drop = on_drop
        self.reset()

    # -- public ----------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget all queued messages and zero the counters (queued messages are not reported)."""
        n = self.num_streams
        # Per stream, unused messages as (stamp_ns, payload) in stamp order. Entries before the
        # cursor have been swept past in the current candidate search ("past" in the C++ code);
        # entries from the cursor on are still ahead of the sweep.
        self._queues: list[list[tuple[int, Any]]] = [[] for _ in range(n)]
        self._cursor = [0] * n
        self._pivot: int | None = None  # stream of the pivot while a candidate exists
        self._pivot_ns = 0
        self._cand_start_ns = 0
        self._cand_end_ns = 0
        # After a queue overflow, a stream may not provide the pivot until a set forms without it.
        self._overflowed = [False] * n
        self._last_ns: list[int | None] = [None] * n
        self._newest_ns: int | None = None  # the newest stamp accepted on any stream (for the lag bounds)
        self._clock_ns: int | None = None  # the latest clock reading given to advance (for the delay bounds)
        self._zero_counters()
        self._pending_drops: list[tuple[int, int, Any]] = []
        self._out: list[SyncedSet] = []

    def add(self, stream: int, stamp_ns: int, payload: Any) -> list[SyncedSet]:
        """Feed one message; returns the sets this message completed (oldest first). SyncError for a stream
        outside ``[0, num_streams)`` or a stamp that is not an integer."""
        stream = check_stream(stream, self.num_streams)
        if type(stamp_ns) is not int:
            if isinstance(stamp_ns, bool) or not isinstance(stamp_ns, numbers.Integral):
                raise SyncError(f"stamp_ns must be an integer (nanoseconds), got {stamp_ns!r}")
            stamp_ns = int(stamp_ns)  # numpy integers: plain ints keep the arithmetic exact
        self._received[stream] += 1
        last = self._last_ns[stream]
        if last is not None and stamp_ns <= last:
            self._out_of_order[stream] += 1
            self._drop(stream, stamp_ns, payload)
            return self._finish()
        if last is not None and stamp_ns - last < self._lower_bounds[stream]:
            self._bound_violations[stream] += 1
        lag = self._lags[stream]
        if lag is not None and self._newest_ns is not None and stamp_ns < self._newest_ns - lag:
            self._lag_violations[stream] += 1
        delay = self._delays[stream]
        if delay is not None and self._clock_ns is not None and stamp_ns < self._clock_ns - delay:
            self._delay_violations[stream] += 1
        self._last_ns[stream] = stamp_ns
        if self._newest_ns is None or stamp_ns > self._newest_ns:
            self._newest_ns = stamp_ns

        queue = self._queues[stream]
        was_exhausted = self._cursor[stream] == len(queue)
        queue.append((stamp_ns, payload))
        if was_exhausted:
            # A stream going from "no head" to "has a head" lets the search advance.
            self._process()
        elif self._pivot is not None:
            # Any other message can still complete the waiting candidate's proof: a newer stamp raises
            # what the lag bounds promise, and a stream the virtual sweep ran out of has one more message.
            self._virtual_search()
            if self._pivot is None:
                self._process()
        if len(queue) > self._queue_size:
            self._overflow(stream)
        return self._finish()

    def advance(self, now_ns: int) -> list[SyncedSet]:
        """The receiver's clock, on the stamps' clock, reads ``now_ns``: the sets that proves optimal.

        With ``max_delay_ns``, every message of stream i that has not been added yet is stamped after
        ``now_ns - max_delay_ns[i]``, which can prove a waiting candidate optimal without a further
        message (a timer calls this while a set waits; a message's own arrival time is a reading too).
        The clock only moves forward (an older reading is ignored). Without delay bounds nothing is proven
        and nothing is emitted. SyncError for a reading that is not an integer.
        """
        if isinstance(now_ns, bool) or not isinstance(now_ns, numbers.Integral):
            raise SyncError(f"now_ns must be an integer (nanoseconds), got {now_ns!r}")
        now_ns = int(now_ns)
        if self._clock_ns is None or now_ns > self._clock_ns:
            self._clock_ns = now_ns
            if self._pivot is not None and any(d is not None for d in self._delays):
                self._virtual_search()
                if self._pivot is None:
                    self._process()
        return self._finish()

    @property
    def waiting(self) -> bool:
        """True while a candidate set waits for its proof (a clock reading may release it)."""
        return self._pivot is not None

    def flush(self) -> list[SyncedSet]:
        """End of input: emit every set that is still decidable and drop the rest.

        With no message to come, an exhausted stream proves the current candidate optimal, and heads
        that can no longer complete a set are dropped.
        """
        while True:
            self._process()
            if self._pivot is not None:
                self._publish()
                continue
            # No candidate and some stream has no head: nothing left can form a set.
            for stream, queue in enumerate(self._queues):
                for stamp_ns, payload in queue:
                    self._drop(stream, stamp_ns, payload)
                queue.clear()
                self._cursor[stream] = 0
            break
        return self._finish()

    def queued(self) -> tuple[int, ...]:
        """Per stream, messages held and not yet decided."""
        return tuple(len(q) for q in self._queues)

    # -- internals ---------------------------------------------------------------------------------
    def _drop(self, stream: int, stamp_ns: int, payload: Any) -> None:
        self._dropped[stream] += 1
        self._pending_drops.append((stream, stamp_ns, payload))

    def _finish(self) -> list[SyncedSet]:
        out, self._out = self._out, []
        if self._pending_drops:
            drops, self._pending_drops = self._pending_drops, []
            if self._on_drop is not None:
                for stream, stamp_ns, payload in drops:
                    self._on_drop(stream, stamp_ns, payload)
        return out

    def _heads(self) -> tuple[int, int, int, int] | None:
        """(start_stream, start_ns, end_stream, end_ns) of the current heads, or None if one is missing.

        Ties: the start is the lowest-index oldest head, the end the highest-index newest head.
        """
        start_i = end_i = -1
        start_ns = end_ns = 0
        for i, queue in enumerate(self._queues):
            c = self._cursor[i]
            if c == len(queue):
                return None
            t = queue[c][0]
            if start_i < 0 or t < start_ns:
                start_i, start_ns = i, t
            if end_i < 0 or t >= end_ns:
                end_i, end_ns = i, t
        return start_i, start_ns, end_i, end_ns

    def _make_candidate(self, start_ns: int, end_ns: int) -> None:
        """The current heads become the candidate; everything swept past before them is dropped."""
        for i, queue in enumerate(self._queues):
            c = self._cursor[i]
            if c:
                for stamp_ns, payload in queue[:c]:
                    self._drop(i, stamp_ns, payload)
                del queue[:c]
                self._cursor[i] = 0
        self._cand_start_ns = start_ns
        self._cand_end_ns = end_ns

    def _worse_or_equal(self, end_ns: int, start_ns: int) -> bool:
        """True when heads spanning [start, end] are not better than the candidate."""
        return (end_ns - self._cand_end_ns) * self._age_factor >= start_ns - self._cand_start_ns

    def _provably_optimal(self, end_ns: int) -> bool:
        """Any later candidate spans [pivot, end] at least; is that already no better?"""
        return (end_ns - self._cand_end_ns) * self._age_factor >= self._pivot_ns - self._cand_start_ns

    def _publish(self) -> None:
        # After _make_candidate the candidate is the first entry of every queue.
        stamps = []
        payloads = []
        for i, queue in enumerate(self._queues):
            stamp_ns, payload = queue.pop(0)
            stamps.append(stamp_ns)
            payloads.append(payload)
            self._cursor[i] = 0
        self._pivot = None
        self._emitted += 1
        self._out.append(SyncedSet(tuple(stamps), tuple(payloads)))

    def _process(self) -> None:
        while True:
            heads = self._heads()
            if heads is None:
                return
            start_i, start_ns, end_i, end_ns = heads
            for i in range(self.num_streams):
                if i != end_i:
                    # These heads were not thrown away for a better partner: the stream is a fair pivot.
                    self._overflowed[i] = False
            if self._pivot is None:
                too_wide = self._max_interval is not None and end_ns - start_ns > self._max_interval
                if too_wide or self._overflowed[end_i]:
                    queue = self._queues[start_i]
                    stamp_ns, payload = queue.pop(0)  # no candidate: cursors are all 0
                    self._drop(start_i, stamp_ns, payload)
                    continue
                self._make_candidate(start_ns, end_ns)
                self._pivot, self._pivot_ns = end_i, end_ns
            elif not self._worse_or_equal(end_ns, start_ns):
                self._make_candidate(start_ns, end_ns)  # same pivot, tighter set
            self._cursor[start_i] += 1  # sweep the window start forward

            if start_i == self._pivot or self._provably_optimal(end_ns):
                self._publish()
            elif self._cursor[start_i] == len(self._queues[start_i]):
                self._virtual_search()

    def _virtual_search(self) -> None:
        """With a stream exhausted, use the per-stream bounds to prove the candidate optimal.

        An exhausted stream's next message cannot be older than its last stamp + its interval bound, nor
        than the newest stamp received - its lag bound, nor than the clock - its delay bound (nor, to
        matter, older than the pivot); sweeping on
        with those optimistic heads either proves that no future set beats the candidate (publish) or
        finds one that might (undo the sweep and wait).
        """
        moved = [0] * self.num_streams
        newest = self._newest_ns if self._newest_ns is not None else self._pivot_ns
        clock = self._clock_ns
        floors = []
        for lag, delay in zip(self._lags, self._delays):
            floor = self._pivot_ns
            if lag is not None:
                floor = max(floor, newest - lag)
            if delay is not None and clock is not None:
                floor = max(floor, clock - delay)
            floors.append(floor)
        while True:
            start_i = end_i = -1
            start_ns = end_ns = 0
            for i, queue in enumerate(self._queues):
                c = self._cursor[i]
                if c < len(queue):
                    t = queue[c][0]
                else:
                    t = max(queue[c - 1][0] + self._lower_bounds[i], floors[i])
                if start_i < 0 or t < start_ns:
                    start_i, start_ns = i, t
                if end_i < 0 or t >= end_ns:
                    end_i, end_ns = i, t
            if self._provably_optimal(end_ns):
                self._publish()
                return
            if not self._worse_or_equal(end_ns, start_ns):
                for i, count in enumerate(moved):
                    self._cursor[i] -= count
                return
            # start_ns < pivot here (at the pivot the two tests above are complementary), so the
            # start is a real queued message, never a virtual one.
            self._cursor[start_i] += 1
            moved[start_i] += 1

    def _overflow(self, stream: int) -> None:
        had_candidate = self._pivot is not None
        for i in range(self.num_streams):
            self._cursor[i] = 0  # abandon the search; swept messages become heads again
        self._pivot = None
        stamp_ns, payload = self._queues[stream].pop(0)
        self._overflow_drops[stream] += 1
        self._drop(stream, stamp_ns, payload)
        self._overflowed[stream] = True
        if had_candidate:
            self._process()


class LatestTimeSynchronizer(_SyncCounters):
    """The "latest" policy: a set goes out the moment every stream has a fresh message, never later.

    ApproximateTime (:class:`ApproximateTimeSynchronizer`) holds a set back until later messages prove
    it optimal -- 20-50 ms at 25-30 Hz sensors. This policy keeps only the newest unused message of each
    stream; when a message completes a full row (every stream has one) the row is emitted at once, if
    its spread fits ``max_interval_ns``; otherwise the oldest member, which no future set within the
    slop can contain, is dropped. Each message is used at most once (a slower stream's frame is never
    repeated in two sets), so the set rate is the slowest stream's and per stream the members only
    move forward, as with ApproximateTime. The cost: members are not matched by stamp, so the spread
    is up to one period of the faster streams (ApproximateTime minimises it), and the sets depend on
    the order in which streams interleave on arrival -- an offline export reproduces a live run only
    as far as the recording's log order equals the node's arrival order.

    Same interface and counters as :class:`ApproximateTimeSynchronizer` (``min_interval_ns`` is only
    used to count ``bound_violations``, for the same diagnostics).
    """

    def __init__(
        self,
        num_streams: int,
        max_interval_ns: int | None = None,
        min_interval_ns: Sequence[int] | None = None,
        on_drop: DropCallback | None = None,
    ) -> None:
        num_streams = _check_int("num_streams", num_streams, 2)
        self.config = SyncConfig(queue_size=1, max_interval_ns=max_interval_ns, policy="latest",
                                 min_interval_ns=None if min_interval_ns is None else tuple(min_interval_ns))
        if self.config.min_interval_ns is not None and len(self.config.min_interval_ns) != num_streams:
            raise SyncError(f"min_interval_ns has {len(self.config.min_interval_ns)} entries for {num_streams} streams")
        self.num_streams = num_streams
        self._max_interval = self.config.max_interval_ns
        self._lower_bounds = list(self.config.min_interval_ns or (0,) * num_streams)
        self._on_drop = on_drop
        self.reset()

    def reset(self) -> None:
        """Forget the held messages and zero the counters (held messages are not reported)."""
        n = self.num_streams
        self._held: list[tuple[int, Any] | None] = [None] * n
        self._last_ns: list[int | None] = [None] * n
        self._zero_counters()

    def add(self, stream: int, stamp_ns: int, payload: Any) -> list[SyncedSet]:
        """Feed one message; returns the set it completed, if any. SyncError for a stream outside
        ``[0, num_streams)`` or a stamp that is not an integer."""
        stream = check_stream(stream, self.num_streams)
        if isinstance(stamp_ns, bool) or not isinstance(stamp_ns, numbers.Integral):
            raise SyncError(f"stamp_ns must be an integer (nanoseconds), got {stamp_ns!r}")
        stream, stamp_ns = int(stream), int(stamp_ns)
        self._received[stream] += 1
        drops: list[tuple[int, int, Any]] = []
        out: list[SyncedSet] = []
        last = self._last_ns[stream]
        if last is not None and stamp_ns <= last:
            self._out_of_order[stream] += 1
            drops.append((stream, stamp_ns, payload))
        else:
            if last is not None and stamp_ns - last < self._lower_bounds[stream]:
                self._bound_violations[stream] += 1
            self._last_ns[stream] = stamp_ns
            superseded = self._held[stream]
            if superseded is not None:
                drops.append((stream, *superseded))
            self._held[stream] = (stamp_ns, payload)
            self._try_emit(out, drops)
        self._report(drops)
        return out

    def _report(self, drops: list[tuple[int, int, Any]]) -> None:
        """Count ``drops`` and hand them to ``on_drop``, once the state is consistent."""
        for drop in drops:
            self._dropped[drop[0]] += 1
        if self._on_drop is not None:
            for drop in drops:
                self._on_drop(*drop)

    def _try_emit(self, out: list[SyncedSet], drops: list[tuple[int, int, Any]]) -> None:
        while all(h is not None for h in self._held):
            held = [h for h in self._held if h is not None]
            stamps = [h[0] for h in held]
            if self._max_interval is not None and max(stamps) - min(stamps) > self._max_interval:
                oldest = stamps.index(min(stamps))
                drops.append((oldest, *held[oldest]))
                self._held[oldest] = None
                continue
            out.append(SyncedSet(tuple(stamps), tuple(h[1] for h in held)))
            self._emitted += 1
            self._held = [None] * self.num_streams
            return

    def advance(self, now_ns: int) -> list[SyncedSet]:
        """A clock reading: this policy never waits, so it releases nothing (the same call as
        :meth:`ApproximateTimeSynchronizer.advance`)."""
        if isinstance(now_ns, bool) or not isinstance(now_ns, numbers.Integral):
            raise SyncError(f"now_ns must be an integer (nanoseconds), got {now_ns!r}")
        return []

    #: this policy never holds a set back
    waiting = False

    def flush(self) -> list[SyncedSet]:
        """End of input: the held messages can no longer complete a set; they are dropped."""
        drops = [(i, *h) for i, h in enumerate(self._held) if h is not None]
        self._held = [None] * self.num_streams
        self._report(drops)
        return []

    def queued(self) -> tuple[int, ...]:
        """Per stream, messages held (0 or 1) and not yet used."""
        return tuple(int(h is not None) for h in self._held)
