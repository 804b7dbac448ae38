"""Per-stream health: message rate, staleness and counts, from receive times (and stamps).

The inference node keeps one :class:`StreamMonitor` per sensor (and one for synchronized sets). A
stream is *stale* when nothing arrived for ``stale_after_s``: the node then reports it on
/diagnostics and stops publishing progress it cannot support, and resumes when data returns. Time is
passed in explicitly (``now_s``), so the logic is testable without clocks or ROS.

Frames lost before a node sees them (a best-effort subscription dropping samples in DDS, a USB camera
skipping frames) leave no trace in the messages a node receives -- ``sensor_msgs/Image`` has no
sequence number -- except a gap in the header stamps of a periodic stream. :class:`StampGaps` counts
those, and a monitor given the stamps reports them as ``missing_estimated``.
"""

from __future__ import annotations

import collections
import dataclasses
import enum
from dataclasses import dataclass
from typing import Mapping, Sequence

from ..errors import ConfigError

__all__ = ["Health", "Level", "StreamStatus", "StreamMonitor", "StreamVerdict", "stream_verdict", "summarize",
           "with_upstream", "SequenceGaps", "StampGaps", "is_backward_jump"]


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
    missing_estimated: int = 0  # frames missing from the stamp sequence (StampGaps); 0 without stamps
    period_ms: float | None = None  # the stream's nominal stamp period as estimated; None until known
    last_rejection: str = ""  # why the latest rejected message was rejected ("" if none was)
    #: where the health was judged: "" here, or the upstream node it was taken from (with_upstream)
    judged_by: str = ""


class StreamMonitor:
    """Rate over a sliding window of receive times, staleness, received / rejected counters.

    ConfigError unless ``stale_after_s`` and ``window_s`` are > 0.
    """

    def __init__(self, name: str, stale_after_s: float = 0.5, window_s: float = 2.0) -> None:
        if stale_after_s <= 0:
            raise ConfigError(f"{name}: stale_after_s must be > 0, got {stale_after_s}")
        if window_s <= 0:
            raise ConfigError(f"{name}: window_s must be > 0, got {window_s}")
        self.name = name
        self.stale_after_s = stale_after_s
        self.window_s = window_s
        self._times: collections.deque[float] = collections.deque()
        self._received = 0
        self._rejected = 0
        self._last_rejection = ""
        self._last: float | None = None
        self.gaps = StampGaps()

    def record(self, now_s: float, stamp_ns: int | None = None) -> None:
        """A valid message arrived at ``now_s`` (monotonic seconds), stamped ``stamp_ns`` if given."""
        self._received += 1
        if stamp_ns is not None:
            self.gaps.observe(stamp_ns)
        self._last = now_s
        self._times.append(now_s)
        self._trim(now_s)

    def reject(self, reason: str = "") -> None:
        """A malformed message arrived and was dropped (``reason``: the error, for diagnostics)."""
        self._rejected += 1
        if reason:
            self._last_rejection = reason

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
            missing_estimated=self.gaps.missing,
            period_ms=None if self.gaps.period_ns is None else self.gaps.period_ns / 1e6,
            last_rejection=self._last_rejection,
        )

    def reset(self) -> None:
        self._times.clear()
        self._last = None
        self.gaps.restart()


class Level(enum.IntEnum):
    """Severity, with diagnostic_msgs/DiagnosticStatus's values."""

    OK = 0
    WARN = 1
    ERROR = 2


@dataclass(frozen=True)
class StreamVerdict:
    """One stream's severity and the reason, for a diagnostics summary that names the culprit."""

    name: str
    level: Level
    reason: str  # "" when OK


def stream_verdict(status: StreamStatus, *, sets_formed: int | None = None, sync_dropped: int = 0,
                   sync_queued: int = 0, sync_out_of_order: int = 0, stamp_note: str = "",
                   stamps_broken: bool = False, stamps_fell_back: bool = False, never_synced_hint: str = "",
                   min_messages: int = 10) -> StreamVerdict:
    """How healthy one input stream is, and why, from its monitor status and the synchronizer's counts.

    ERROR when nothing can come of the stream: every message rejected (e.g. by its encoding), header
    stamps that are zero or frozen with stamp source ``header``, or ``min_messages`` received and every
    one dropped by the synchronizer (never part of a set). WARN when it is waiting, stale, running on
    receipt time by the ``auto`` fallback, or has some messages rejected. ``sets_formed`` is the number
    of sets the synchronizer emitted (None: this node does not synchronize).
    """
    name = status.name
    if status.received == 0 and status.rejected > 0:
        return StreamVerdict(name, Level.ERROR, f"every message rejected ({status.rejected}): {status.last_rejection}")
    if status.health is Health.WAITING:
        return StreamVerdict(name, Level.WARN, "waiting (nothing received yet)")
    if stamps_broken:
        return StreamVerdict(name, Level.ERROR, stamp_note or "zero or frozen header stamps")
    if sets_formed == 0 and status.received >= min_messages and sync_dropped + sync_queued >= status.received:
        if sync_out_of_order >= status.received // 2:
            cause = f"{sync_out_of_order} stamps not newer than the previous one (zero or frozen stamps?)"
        else:
            cause = never_synced_hint or "no partner message within the slop"
        return StreamVerdict(name, Level.ERROR,
                             f"never synchronized: none of {status.received} messages in a set "
                             f"({sync_dropped} dropped, {sync_queued} queued), {cause}")
    if status.health is Health.STALE:
        age = "" if status.age_s is None else f", nothing for {status.age_s:.1f} s"
        source = f" (reported by {status.judged_by})" if status.judged_by else ""
        return StreamVerdict(name, Level.WARN, f"stale{age}{source}")
    if stamps_fell_back:
        return StreamVerdict(name, Level.WARN, stamp_note)
    if status.rejected:
        return StreamVerdict(name, Level.WARN, f"{status.rejected} message(s) rejected: {status.last_rejection}")
    return StreamVerdict(name, Level.OK, "")


def summarize(verdicts: Sequence[StreamVerdict]) -> tuple[Level, str]:
    """The worst level and a message naming every stream that is not OK (worst first), or ``"ok"``."""
    bad = sorted((v for v in verdicts if v.level is not Level.OK), key=lambda v: -int(v.level))
    if not bad:
        return Level.OK, "ok"
    return bad[0].level, "; ".join(f"{v.name}: {v.reason}" for v in bad)


def with_upstream(local: Sequence[StreamStatus], upstream: Mapping[str, Health], judged_by: str) -> tuple[StreamStatus, ...]:
    """Per-stream statuses where the upstream node's word replaces a local judgement that cannot tell.

    A node fed synchronized sets sees all three streams stop together when one sensor stops; the
    synchronizer upstream saw each stream. For every stream that is not OK here, the upstream health is
    taken (marked ``judged_by``); streams the upstream does not report keep the local status.
    If the upstream calls every one of those streams OK, it cannot explain what is seen here (the sets
    stopped for another reason), and the local statuses are returned unchanged.
    """
    troubled = [s for s in local if s.health is not Health.OK and s.name in upstream]
    if not any(upstream[s.name] is not Health.OK for s in troubled):
        return tuple(local)
    out = []
    for status in local:
        theirs = upstream.get(status.name)
        if status.health is not Health.OK and theirs is not None:
            status = dataclasses.replace(status, health=theirs, judged_by=judged_by)
        out.append(status)
    return tuple(out)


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


class StampGaps:
    """Frames missing from a periodic stream, estimated from its header stamps.

    The nominal period is the median of the last ``history`` stamp intervals (robust to jitter and to
    the gaps themselves). An interval longer than ``factor`` periods and at most ``max_gap_s`` counts
    ``round(interval / period) - 1`` missing frames; a longer one is a stall (the staleness monitor's
    business), counted in ``stalls``, not as missing frames. A stamp going backwards (a restarted
    driver, a looping bag) starts the sequence over without counting anything; the period is kept.
    Nothing is counted before ``min_intervals`` intervals have fixed the period. Intervals shorter than
    ``min_interval_s`` (no camera or GelSight streams at 1 kHz) are bursts -- stamps taken on arrival by a
    node catching up on a backlog -- and never enter the period, which they would shrink until every
    ordinary interval counted thousands of missing frames. ConfigError unless 1 <= ``min_intervals`` <=
    ``history``, ``factor`` > 1 and 0 <= ``min_interval_s`` < ``max_gap_s``.
    """

    def __init__(self, history: int = 64, factor: float = 1.5, max_gap_s: float = 1.0,
                 min_intervals: int = 8, min_interval_s: float = 0.001) -> None:
        if history < 1 or min_intervals < 1 or min_intervals > history:
            raise ConfigError(f"StampGaps: need 1 <= min_intervals <= history, got {min_intervals}, {history}")
        if factor <= 1.0 or max_gap_s <= 0:
            raise ConfigError(f"StampGaps: factor must be > 1 and max_gap_s > 0, got {factor}, {max_gap_s}")
        if not 0 <= min_interval_s < max_gap_s:
            raise ConfigError(f"StampGaps: need 0 <= min_interval_s < max_gap_s, got {min_interval_s}, {max_gap_s}")
        self.factor = factor
        self.min_interval_ns = int(min_interval_s * 1e9)
        self.max_gap_ns = int(max_gap_s * 1e9)
        self.min_intervals = min_intervals
        self._intervals: collections.deque[int] = collections.deque(maxlen=history)
        self._last: int | None = None
        self.period_ns: float | None = None
        self.missing = 0
        self.stalls = 0

    def observe(self, stamp_ns: int) -> int:
        """Record the next stamp; returns how many frames are missing right before it."""
        stamp_ns = int(stamp_ns)
        last, self._last = self._last, stamp_ns
        if last is None:
            return 0
        interval = stamp_ns - last
        if interval <= 0:
            return 0  # a duplicate stamp, or a new timeline (measured from this stamp on)
        if interval < self.min_interval_ns:
            return 0  # a burst: not a frame period
        period = self.period_ns
        if period is not None and interval > self.factor * period:
            if interval > self.max_gap_ns:
                self.stalls += 1
                return 0
            gap = max(0, round(interval / period) - 1)
            self.missing += gap
            return gap
        self._intervals.append(interval)
        if len(self._intervals) >= self.min_intervals:
            ordered = sorted(self._intervals)
            self.period_ns = float(ordered[len(ordered) // 2])
        return 0

    def restart(self) -> None:
        """Forget the last stamp (a new timeline); counts and the period estimate are kept."""
        self._last = None


def is_backward_jump(previous_ns: int | None, stamp_ns: int, tolerance_ns: int = 500_000_000) -> bool:
    """True when ``stamp_ns`` lies more than ``tolerance_ns`` before ``previous_ns``.

    A recording played in a loop, a restarted driver or a reset simulation clock all show up as a
    large backward jump of the message stamps; small reorderings (jitter) do not count.
    """
    return previous_ns is not None and stamp_ns < previous_ns - tolerance_ns
