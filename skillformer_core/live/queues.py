"""A bounded, thread-safe, drop-oldest queue between a subscription callback and a worker.

ROS callbacks must stay tiny: they only ``put`` here and return. When the worker falls behind, the
oldest item is discarded (fresh sensor data beats stale data for an online estimator) and counted, so
diagnostics can report queue drops instead of the node silently lagging.

A queue may have a second, lower-priority lane (``side_size``): work that helps the main items but is
not one of them (frames to encode ahead of their synchronized set). :meth:`DropOldestQueue.get_any`
returns a side item only while no main item waits, so that work never delays a main item it was
queued after.
"""

from __future__ import annotations

import collections
import threading
from typing import Any, Generic, TypeVar

from ..errors import ConfigError

__all__ = ["DropOldestQueue"]

T = TypeVar("T")


def _append(lane: collections.deque[Any], maxsize: int, item: Any) -> tuple[Any] | None:
    """Append ``item`` to ``lane``, first evicting its oldest item when it holds ``maxsize``: ``(evicted,)``."""
    evicted = (lane.popleft(),) if len(lane) >= maxsize else None
    lane.append(item)
    return evicted


class DropOldestQueue(Generic[T]):
    """FIFO of at most ``maxsize`` items; ``put`` never blocks and evicts the oldest item when full.

    With ``side_size`` > 0 a side lane of at most that many items (``put_side``, evicting its oldest
    too; :meth:`get_any` takes from it only when the main lane is empty). ConfigError for
    ``maxsize < 1`` or ``side_size < 0``.
    """

    def __init__(self, maxsize: int, side_size: int = 0) -> None:
        if maxsize < 1:
            raise ConfigError(f"DropOldestQueue maxsize must be >= 1, got {maxsize}")
        if side_size < 0:
            raise ConfigError(f"DropOldestQueue side_size must be >= 0, got {side_size}")
        self._items: collections.deque[T] = collections.deque()
        self._side: collections.deque[Any] = collections.deque()
        self._side_size = side_size
        self._side_dropped = 0
        self._maxsize = maxsize
        self._cond = threading.Condition()
        self._dropped = 0
        self._put = 0
        self._closed = False

    @property
    def maxsize(self) -> int:
        return self._maxsize

    @property
    def dropped(self) -> int:
        """Items evicted because the queue was full."""
        with self._cond:
            return self._dropped

    @property
    def total_put(self) -> int:
        with self._cond:
            return self._put

    @property
    def side_dropped(self) -> int:
        """Side-lane items evicted because that lane was full."""
        with self._cond:
            return self._side_dropped

    def __len__(self) -> int:
        """Items waiting in the main lane."""
        with self._cond:
            return len(self._items)

    def put(self, item: T) -> T | None:
        """Append ``item``; return the evicted oldest item, if any."""
        with self._cond:
            evicted = _append(self._items, self._maxsize, item)
            self._dropped += evicted is not None
            self._put += 1
            self._cond.notify()
            return evicted[0] if evicted else None

    def put_side(self, item: Any) -> Any | None:
        """Append ``item`` to the side lane; return the evicted oldest side item, if any.
        ConfigError where the queue has no side lane."""
        if self._side_size == 0:
            raise ConfigError("this DropOldestQueue has no side lane (side_size=0)")
        with self._cond:
            evicted = _append(self._side, self._side_size, item)
            self._side_dropped += evicted is not None
            self._cond.notify()
            return evicted[0] if evicted else None

    def get(self, timeout_s: float | None = None) -> T | None:
        """Oldest main item, waiting up to ``timeout_s``; ``None`` on timeout or once closed and empty."""
        with self._cond:
            if not self._items and not self._closed:
                self._cond.wait(timeout_s)
            if self._items:
                return self._items.popleft()
            return None

    def get_any(self, timeout_s: float | None = None) -> tuple[T | Any, bool] | None:
        """``(item, from_side)``: the oldest main item, else the oldest side item, waiting up to
        ``timeout_s`` for either; ``None`` on timeout or once closed and empty."""
        with self._cond:
            if not self._items and not self._side and not self._closed:
                self._cond.wait(timeout_s)
            if self._items:
                return self._items.popleft(), False
            if self._side:
                return self._side.popleft(), True
            return None

    def clear(self) -> int:
        """Discard all queued items of both lanes (not counted as drops); return how many main items
        were discarded."""
        with self._cond:
            count = len(self._items)
            self._items.clear()
            self._side.clear()
            return count

    def close(self) -> None:
        """Wake every waiting ``get`` (used at shutdown)."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        with self._cond:
            return self._closed
