"""Which time stamps a sensor stream is synchronized by: its header stamps, or the time it arrived.

Most drivers stamp ``header.stamp`` with the capture (or publish) time. Some never stamp it: GelSight's own
ROS 2 example publisher leaves every stamp at 0, and others stamp once and never again. Synchronizing by
such stamps forms no set at all (every message after the first is "out of order"). message_filters'
answer is ``allow_headerless``: the receipt time stands in for the stamp. Here every stream has a
*stamp source*:

* ``header``: the header stamp, always (what every node did before this option existed);
* ``receipt``: the time the message arrived -- live the node's clock on arrival, offline the recording's
  log time (what the recorder's clock said on arrival, so offline and live agree);
* ``auto`` (the default): the header stamp, falling back to receipt time for a stream whose stamps are
  zero (the first zero stamp decides) or frozen (``frozen_after`` consecutive messages repeating the
  previous stamp). The fallback is one-way for the life of the stream and is reported
  (:attr:`StreamStamps.note`), so a log line and /diagnostics say which stream runs on receipt time and why.

:func:`stamp_quality` describes a recorded stamp sequence for ``skillformer-bag info`` and export errors,
so zero or frozen stamps are called that, never "out of order" or a slop problem. Pure Python; the live
nodes, the exporter and the bag tool share it.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Sequence

from ..errors import ConfigError

__all__ = ["STAMP_SOURCES", "StampFault", "StreamStamps", "StampQuality", "stamp_quality", "check_stamp_source"]

#: Stamp sources a stream may be configured with.
STAMP_SOURCES = ("header", "receipt", "auto")


class StampFault(str, enum.Enum):
    """What is wrong with a stream's header stamps."""

    ZERO = "zero stamps"  # header.stamp left at 0 (the driver never stamps)
    FROZEN = "frozen stamps"  # the same non-zero stamp again and again


def check_stamp_source(name: str, value: str) -> str:
    """``value`` if it is one of :data:`STAMP_SOURCES`; :class:`ConfigError` naming ``name`` otherwise."""
    if value not in STAMP_SOURCES:
        raise ConfigError(f"{name} must be one of {list(STAMP_SOURCES)}, got {value!r}")
    return value


class StreamStamps:
    """Per message, the stamp a stream is synchronized by (see the module docstring for the rule).

    ConfigError for an unknown ``source`` or a ``frozen_after`` that is not an integer >= 1.
    """

    def __init__(self, name: str, source: str = "auto", frozen_after: int = 3) -> None:
        check_stamp_source(f"{name} stamp source", source)
        if isinstance(frozen_after, bool) or not isinstance(frozen_after, int) or frozen_after < 1:
            raise ConfigError(f"{name}: frozen_after must be an integer >= 1, got {frozen_after!r}")
        self.name = name
        self.source = source
        self.frozen_after = frozen_after
        #: "header" or "receipt": what the latest message was stamped with.
        self.using = "receipt" if source == "receipt" else "header"
        #: The fault seen in the header stamps (kept after an auto fallback; None while they look fine).
        self.fault: StampFault | None = None
        self.messages = 0
        self.zero_stamps = 0  # messages whose header stamp was 0
        self.repeated_stamps = 0  # messages whose header stamp equalled the previous one
        #: Index of the message from which on receipt time was used by the auto fallback (None: no fallback).
        self.fell_back_at: int | None = None
        self._previous: int | None = None
        self._run = 0  # consecutive repeats of the previous stamp

    def choose(self, header_ns: int, receipt_ns: int) -> int:
        """The stamp of one message, given its header stamp and its receipt (or log) time."""
        header_ns, receipt_ns = int(header_ns), int(receipt_ns)
        index = self.messages
        self.messages += 1
        if header_ns == 0:
            self.zero_stamps += 1
            self.fault = StampFault.ZERO
        elif header_ns == self._previous:
            self.repeated_stamps += 1
            self._run += 1
            if self._run >= self.frozen_after and self.fault is None:
                self.fault = StampFault.FROZEN
        else:
            self._run = 0
        self._previous = header_ns
        if self.source == "auto" and self.fault is not None and self.using == "header":
            self.using = "receipt"
            self.fell_back_at = index
        return receipt_ns if self.using == "receipt" else header_ns

    @property
    def fallback(self) -> bool:
        """True when ``auto`` switched this stream to receipt time."""
        return self.fell_back_at is not None

    @property
    def broken(self) -> bool:
        """True when the stream is synchronized by header stamps that are zero or frozen (sets cannot form)."""
        return self.using == "header" and self.fault is not None

    @property
    def note(self) -> str:
        """One line on the stamps of this stream ("" when header stamps are used and look fine)."""
        if self.fallback:
            return f"{self.name}: {self.fault.value} in the header, using receipt time (stamp source auto)"
        if self.broken:
            assert self.fault is not None
            return (f"{self.name}: {self.fault.value} in the header and stamp source 'header': no set can "
                    f"form; use stamp source auto or receipt")
        if self.source == "receipt":
            return f"{self.name}: using receipt time (stamp source receipt)"
        return ""

    def reset(self) -> None:
        """Forget the previous stamp (a new timeline); the choice made and the counts are kept."""
        self._previous = None
        self._run = 0


@dataclass(frozen=True)
class StampQuality:
    """What a sequence of header stamps looks like."""

    count: int
    zero: int  # stamps equal to 0
    repeated: int  # stamps equal to their predecessor (zeros included)
    backwards: int  # stamps older than their predecessor
    fault: StampFault | None  # ZERO when every stamp is 0, FROZEN when most repeat; None otherwise

    @property
    def label(self) -> str:
        """``"ok"``, ``"zero stamps (all 0)"``, ``"frozen stamps (N of M repeat)"``, ``"out of order (N)"`` ..."""
        if self.fault is StampFault.ZERO:
            return f"zero stamps ({'all' if self.zero == self.count else self.zero} of {self.count} are 0)"
        if self.fault is StampFault.FROZEN:
            return f"frozen stamps ({self.repeated} of {self.count} repeat the previous one)"
        if self.zero:
            return f"{self.zero} zero stamp(s)"
        if self.backwards:
            return f"out of order ({self.backwards} step(s) back)"
        if self.repeated:
            return f"{self.repeated} repeated stamp(s)"
        return "ok"


def stamp_quality(stamps: Sequence[int]) -> StampQuality:
    """Zero, repeated and backward stamps of one stream's header stamps (in arrival order).

    The fault is ZERO when at least half of the stamps are 0, FROZEN when at least half repeat their
    predecessor: such a stream cannot be synchronized by its header (``auto`` falls back to receipt time).
    """
    values = [int(s) for s in stamps]
    count = len(values)
    zero = sum(1 for s in values if s == 0)
    repeated = sum(1 for a, b in zip(values, values[1:]) if b == a)
    backwards = sum(1 for a, b in zip(values, values[1:]) if b < a)
    fault = None
    if count and 2 * zero >= count:
        fault = StampFault.ZERO
    elif count > 1 and 2 * repeated >= count - 1:
        fault = StampFault.FROZEN
    return StampQuality(count, zero, repeated, backwards, fault)
