"""The synchronizer as the live nodes use it: ApproximateTime plus recovery from clock jumps.

Offline, a recording's stamps only move forward. Live, they can jump backwards: a bag played in a
loop, a driver restarted with a reset clock, a simulator reset. The plain policy would then treat
every new message as out of order and drop it forever. :class:`LiveSynchronizer` detects a backward
jump larger than ``jump_tolerance_ns`` on any stream and starts over, counting the reset; drop counts
accumulate across resets so diagnostics never go backwards. The sync node and the inference node's
in-process mode both use this one class, around the one core policy.
"""

from __future__ import annotations

from typing import Any

from .monitor import is_backward_jump
from .sync import SyncConfig, SyncedSet

__all__ = ["LiveSynchronizer"]


class LiveSynchronizer:
    """``add(stream, stamp_ns, payload) -> completed sets``, resetting on a backward clock jump."""

    def __init__(self, num_streams: int = 3, queue_size: int = 30, max_interval_ns: int | None = None,
                 age_penalty: float = 0.0, jump_tolerance_ns: int = 500_000_000,
                 min_interval_ns: tuple[int, ...] | None = None, policy: str = "approximate") -> None:
        config = SyncConfig(queue_size=queue_size, max_interval_ns=max_interval_ns, age_penalty=age_penalty,
                            min_interval_ns=min_interval_ns, policy=policy)
        self.policy = policy
        self._sync = config.make(num_streams)
        self._jump_tolerance_ns = jump_tolerance_ns
        self._last: list[int | None] = [None] * num_streams
        self._dropped_before = [0] * num_streams
        self._violations_before = [0] * num_streams
        self.clock_resets = 0

    def add(self, stream: int, stamp_ns: int, payload: Any) -> list[SyncedSet]:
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
        self._sync.reset()
        self._last = [None] * len(self._last)

    def queued(self) -> tuple[int, ...]:
        """Per stream, messages held and not yet decided."""
        return self._sync.queued()

    @property
    def dropped(self) -> tuple[int, ...]:
        """Per-stream messages never used in a set, since construction."""
        return tuple(a + b for a, b in zip(self._dropped_before, self._sync.dropped))

    @property
    def bound_violations(self) -> tuple[int, ...]:
        """Per-stream gaps below the configured ``min_interval_ns`` bound, since construction."""
        current = self._sync.stats()["bound_violations"]
        return tuple(a + b for a, b in zip(self._violations_before, current))
