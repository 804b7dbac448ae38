"""Per-stream health: message rate, staleness and counts, from receive times only.

The inference node keeps one :class:`StreamMonitor` per sensor (and one for synchronized sets). A
stream is *stale* when nothing arrived for ``stale_after_s``: the node then reports it on
/diagnostics and stops publishing progress it cannot support, and resumes when data returns. Time is
passed in explicitly (``now_s``), so the logic is testable without clocks or ROS.
"""

from __future__ import annotations

import collections
import enum
from dataclasses import dataclass

__all__ = ["Health", "StreamStatus", "StreamMonitor", "SequenceGaps", "is_backward_jump"]


class Health(str, enum.Enum):
    OK = "ok"
    WAITING = "waiting"  # never received anything yet
    STALE = "stale"  # received before, but nothing for stale_after_s


@dataclass(frozen=True)
class StreamStatus:
    name: str
    health: Health
    rate_hz: float
    received: int
    rejected: int
    age_s: float | None  # seconds since the last message; None if never received


class StreamMonitor:
    """Rate over a sliding window of receive times, staleness, received / rejected counters."""

    def __init__(self, name: str, stale_after_s: float = 0.5, window_s: float = 2.0) -> None:
        if stale_after_s <= 0:
            raise ValueError(f"{name}: stale_after_s must be > 0, got {stale_after_s}")
        if window_s <= 0:
            raise ValueError(f"{name}: window_s must be > 0, got {window_s}")
        self.name = name
        self.stale_after_s = stale_after_s
        self.window_s = window_s
        self._times: collections.deque[float] = collections.deque()
        self._received = 0
        self._rejected = 0
        self._last: float | None = None

    def record(self, now_s: float) -> None:
        """A valid message arrived at ``now_s`` (monotonic seconds)."""
        self._received += 1
        self._last = now_s
        self._times.append(now_s)
        self._trim(now_s)

    def reject(self) -> None:
        """A malformed message arrived and was dropped."""
        self._rejected += 1

    def _trim(self, now_s: float) -> None:
        while self._times and self._times[0] < now_s - self.window_s:
            self._times.popleft()

    def health(self, now_s: float) -> Health:
        if self._last is None:
            return Health.WAITING
        return Health.STALE if now_s - self._last > self.stale_after_s else Health.OK

    def rate_hz(self, now_s: float) -> float:
        self._trim(now_s)
        if len(self._times) < 2:
            return 0.0
        span = now_s - self._times[0]
        return (len(self._times) - 1) / span if span > 0 else 0.0

    def status(self, now_s: float) -> StreamStatus:
        return StreamStatus(
            name=self.name,
            health=self.health(now_s),
            rate_hz=self.rate_hz(now_s),
            received=self._received,
            rejected=self._rejected,
            age_s=None if self._last is None else now_s - self._last,
        )

    def reset(self) -> None:
        self._times.clear()
        self._last = None


class SequenceGaps:
    """Messages missing from a numbered stream (a publisher's sequence counter, e.g.
    ``SyncedObservation.sequence``): a jump forward counts the numbers skipped; the counter going back
    (the publisher restarted) is counted as a restart, not as missing messages."""

    def __init__(self) -> None:
        self.missing = 0
        self.restarts = 0
        self._last: int | None = None

    def observe(self, sequence: int) -> int:
        """Record ``sequence``; returns how many numbers were skipped since the previous one."""
        gap = 0
        if self._last is not None:
            if sequence > self._last:
                gap = sequence - self._last - 1
            elif sequence < self._last:
                self.restarts += 1
        self._last = sequence
        self.missing += gap
        return gap


def is_backward_jump(previous_ns: int | None, stamp_ns: int, tolerance_ns: int = 500_000_000) -> bool:
    """True when ``stamp_ns`` lies more than ``tolerance_ns`` before ``previous_ns``.

    A recording played in a loop, a restarted driver or a reset simulation clock all show up as a
    large backward jump of the message stamps; small reorderings (jitter) do not count.
    """
    return previous_ns is not None and stamp_ns < previous_ns - tolerance_ns
