"""The synchronizer as the live nodes use it: ApproximateTime plus recovery from clock jumps.

Offline, a recording's stamps only move forward. Live, they can jump backwards: a bag played in a
loop, a driver restarted with a reset clock, a simulator reset. The plain policy would then treat
every new message as out of order and drop it forever. :class:`LiveSynchronizer` detects a backward
jump larger than ``jump_tolerance_ns`` on any stream and starts over, counting the reset; drop counts
accumulate across resets so diagnostics never go backwards. The sync node and the inference node's
in-process mode both use this one class, around the one core policy.

:meth:`LiveSynchronizer.add_message` also picks each message's stamp by its stream's stamp source
(:class:`~skillformer_core.sync.stamps.StreamStamps`: header, receipt, or auto), so a driver that never stamps
its messages still synchronizes, on receipt time.

With ``max_delay_ns`` (how long after its stamp a stream's message arrives at most, on the node's clock)
the node's clock releases sets: every message's receipt time is a clock reading, and :meth:`advance`
takes one from a timer, so a set that ApproximateTime holds back goes out once the clock proves that
no better partner can still arrive, not when the next message happens to. That is only sound while the
stamps are on the node's clock: while the latest message of any stream arrived later than its bound
after its stamp (a bag played without ``use_sim_time``, a driver on another clock, a transport stall),
the clock proves nothing (:attr:`clock_release` says why) and sets wait for messages as without it.
"""

from __future__ import annotations

from typing import Any, Sequence

from .monitor import StreamStatus, StreamVerdict, is_backward_jump, stream_verdict
from .stamps import StreamStamps
from .policy import SyncConfig, SyncedSet, check_stream
from ..streams import STREAMS

__all__ = ["LiveSynchronizer"]


class LiveSynchronizer:
    """``add(stream, stamp_ns, payload) -> completed sets``, resetting on a backward clock jump.

    Invalid synchronizer options raise SyncError (:class:`~.policy.SyncConfig`), an unknown stamp source
    ConfigError.
    """

    def __init__(self, num_streams: int = 3, queue_size: int = 30, max_interval_ns: int | None = None,
                 age_penalty: float = 0.0, jump_tolerance_ns: int = 500_000_000,
                 min_interval_ns: tuple[int, ...] | None = None, policy: str = "approximate",
                 stamp_sources: tuple[str, ...] | None = None,
                 stream_names: tuple[str, ...] = STREAMS,
                 max_lag_ns: tuple[int | None, ...] | None = None,
                 max_delay_ns: tuple[int | None, ...] | None = None) -> None:
        sources = stamp_sources or ("header",) * num_streams
        names = stream_names if len(stream_names) == num_streams else tuple(f"stream{i}" for i in range(num_streams))
        #: per stream, how its stamps are chosen and what was seen in its header stamps
        self.stamps = [StreamStamps(name, source) for name, source in zip(names, sources)]
        config = SyncConfig(queue_size=queue_size, max_interval_ns=max_interval_ns, age_penalty=age_penalty,
                            min_interval_ns=min_interval_ns, max_lag_ns=max_lag_ns, max_delay_ns=max_delay_ns,
                            policy=policy)
        self.policy = policy
        self._sync = config.make(num_streams)
        self._delays = tuple(config.max_delay_ns or (None,) * num_streams)
        self._clocked = any(d is not None for d in self._delays)
        self._delay_violations = [0] * num_streams
        self._names = names
        #: per stream, how long after its stamp its latest message arrived (ns; None before one; 0 on receipt time)
        self.last_delay_ns: list[int | None] = [None] * num_streams
        #: per stream, the longest such delay seen since construction (ns)
        self.max_delay_seen_ns: list[int | None] = [None] * num_streams
        self._jump_tolerance_ns = jump_tolerance_ns
        self._last: list[int | None] = [None] * num_streams
        self._dropped_before = [0] * num_streams
        self._violations_before = [0] * num_streams
        self._lag_violations_before = [0] * num_streams
        self._out_of_order_before = [0] * num_streams
        self._emitted_before = 0
        self.clock_resets = 0

    def add_message(self, stream: int, header_ns: int, receipt_ns: int, payload: Any) -> list[SyncedSet]:
        """Feed one message stamped by its stream's stamp source (header stamp or receipt time); SyncError
        for a stream outside ``[0, num_streams)``."""
        stream = check_stream(stream, len(self._last))
        stamp_ns = self.stamps[stream].choose(header_ns, receipt_ns)
        released: list[SyncedSet] = []
        delay = int(receipt_ns) - int(stamp_ns)  # measured with or without a bound: it is what a bound must cover
        bound = self._delays[stream]
        if bound is not None and delay > bound:
            self._delay_violations[stream] += 1
        self.last_delay_ns[stream] = delay
        seen = self.max_delay_seen_ns[stream]
        self.max_delay_seen_ns[stream] = delay if seen is None else max(seen, delay)
        if self._clocked:
            released = self.advance(receipt_ns)  # this message is stamped after receipt - its bound, if on time
        return released + self.add(stream, stamp_ns, payload)

    def advance(self, now_ns: int) -> list[SyncedSet]:
        """The node's clock reads ``now_ns``: the sets it proves optimal with the delay bounds (none without
        them, or while :attr:`clock_release` is suspended). SyncError for a reading that is not an integer."""
        if self.clock_release != "on":
            return []
        return self._sync.advance(now_ns)

    @property
    def clock_release(self) -> str:
        """"on", "off" (no delay bound, or the latest policy) or "suspended: <why>" (see the module docstring)."""
        if self.policy != "approximate" or all(d is None for d in self._delays):
            return "off"
        for name, bound, delay in zip(self._names, self._delays, self.last_delay_ns):
            if bound is not None and delay is not None and delay > bound:
                return (f"suspended: {name}'s latest message arrived {delay / 1e6:.1f} ms after its stamp "
                        f"(bound {bound / 1e6:.1f} ms)")
        return "on"

    @property
    def waiting(self) -> bool:
        """True while a set waits for the proof that it is optimal (a clock reading may release it)."""
        return bool(self._sync.waiting)

    def add(self, stream: int, stamp_ns: int, payload: Any) -> list[SyncedSet]:
        """Feed one message at ``stamp_ns``; the sets it completed. SyncError for a stream outside
        ``[0, num_streams)`` or a stamp that is not an integer."""
        stream = check_stream(stream, len(self._last))
        if is_backward_jump(self._last[stream], stamp_ns, self._jump_tolerance_ns):
            self.reset()
            self.clock_resets += 1
        self._last[stream] = stamp_ns
        return self._sync.add(stream, stamp_ns, payload)

    def reset(self) -> None:
        """Forget queued messages (a new timeline), counting them as dropped; cumulative counts are kept.

        So every message is accounted for: used in a set, dropped, or still queued (:meth:`queued`).
        """
        self._dropped_before = [d + q for d, q in zip(self.dropped, self._sync.queued())]
        self._violations_before = list(self.bound_violations)
        self._lag_violations_before = list(self.lag_violations)
        self._out_of_order_before = list(self.out_of_order)
        self._emitted_before = self.emitted
        self._sync.reset()
        for stamps in self.stamps:
            stamps.reset()
        self._last = [None] * len(self._last)
        self.last_delay_ns = [None] * len(self._last)

    def queued(self) -> tuple[int, ...]:
        """Per stream, messages held and not yet decided."""
        return self._sync.queued()

    @property
    def dropped(self) -> tuple[int, ...]:
        """Per-stream messages never used in a set, since construction."""
        return tuple(a + b for a, b in zip(self._dropped_before, self._sync.dropped))

    @property
    def emitted(self) -> int:
        """Sets emitted since construction."""
        return self._emitted_before + self._sync.emitted

    @property
    def out_of_order(self) -> tuple[int, ...]:
        """Per-stream messages dropped because their stamp was not newer than the stream's previous one."""
        current = self._sync.stats()["out_of_order"]
        return tuple(a + b for a, b in zip(self._out_of_order_before, current))

    @property
    def bound_violations(self) -> tuple[int, ...]:
        """Per-stream gaps below the configured ``min_interval_ns`` bound, since construction."""
        current = self._sync.stats()["bound_violations"]
        return tuple(a + b for a, b in zip(self._violations_before, current))

    @property
    def lag_violations(self) -> tuple[int, ...]:
        """Per-stream messages that arrived later than the configured ``max_lag_ns`` bound, since construction."""
        current = self._sync.stats()["lag_violations"]
        return tuple(a + b for a, b in zip(self._lag_violations_before, current))

    @property
    def delay_violations(self) -> tuple[int, ...]:
        """Per-stream messages received later than the configured ``max_delay_ns`` bound after their stamp,
        since construction."""
        return tuple(self._delay_violations)

    # ------------------------------------------------------------------------------ diagnostics
    def last_stamps(self) -> tuple[int | None, ...]:
        """Per stream, the stamp of its latest accepted message (None before one)."""
        return tuple(self._last)

    def gap_stamps(self) -> tuple[int | None, ...]:
        """Per stream, the latest stamp when it is the driver's header stamp, else None.

        Frame loss is estimated from gaps in header stamps (:class:`~skillformer_core.sync.monitor.StampGaps`).
        A stream on receipt time (``receipt``, or ``auto`` after a stamp fault) is stamped by its arrival:
        a starved node receives a backlog in a burst, so its gaps measure the node's scheduling, not lost
        frames, and must not be counted as such.
        """
        return tuple(None if self.stamps[i].using != "header" else stamp for i, stamp in enumerate(self._last))

    def verdicts(self, statuses: Sequence[StreamStatus], slop_ns: int | None = None) -> list[StreamVerdict]:
        """Per stream, how healthy it is and why (:func:`~skillformer_core.sync.monitor.stream_verdict`), with the
        synchronizer's counts and the stamp sources; a stream that never synchronizes is told apart from
        one that waits for such a partner, and from one whose stamps run on another clock."""
        dropped, queued, ooo = self.dropped, self.queued(), self.out_of_order
        culprits = [i for i, st in enumerate(statuses)
                    if self.stamps[i].broken or (st.received and ooo[i] >= st.received // 2 and ooo[i] > 0)]
        last = self.last_stamps()
        out = []
        for i, status in enumerate(statuses):
            hint = ""
            if culprits and i not in culprits:
                hint = f"waiting for {', '.join(statuses[c].name for c in culprits)}, which never synchronizes"
            elif last[i] is not None:
                others = [(statuses[j].name, last[j]) for j in range(len(statuses)) if j != i and last[j] is not None]
                if others:
                    name, stamp = max(others, key=lambda o: abs(o[1] - last[i]))  # type: ignore[operator]
                    offset_s = (last[i] - stamp) / 1e9  # type: ignore[operator]
                    if slop_ns is None or abs(offset_s) * 1e9 > slop_ns:
                        hint = (f"its stamps are {offset_s:+.3f} s from {name}'s (another clock? give both the "
                                "same stamp source, or check the drivers' clocks)")
            stamps = self.stamps[i]
            out.append(stream_verdict(status, sets_formed=self.emitted, sync_dropped=dropped[i], sync_queued=queued[i],
                                      sync_out_of_order=ooo[i], stamp_note=stamps.note, stamps_broken=stamps.broken,
                                      stamps_fell_back=stamps.fallback, never_synced_hint=hint))
        return out
