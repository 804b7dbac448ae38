"""A bounded, thread-safe, drop-oldest queue between a subscription callback and a worker.

ROS callbacks must stay tiny: they only ``put`` here and return. When the worker falls behind, the
oldest item is discarded (fresh sensor data beats stale data for an online estimator) and counted, so
diagnostics can report queue drops instead of the node silently lagging.
"""

from __future__ import annotations

import collections
import threading
from typing import Generic, TypeVar

from ..errors import ConfigError

__all__ = ["DropOldestQueue"]

T = TypeVar("T")


class DropOldestQueue(Generic[T]):
    """FIFO of at most ``maxsize`` items; ``put`` never blocks and evicts the oldest item when full.

    ConfigError for ``maxsize < 1``.
    """

    def __init__(self, maxsize: int) -> None:
        if maxsize < 1:
            raise ConfigError(f"DropOldestQueue maxsize must be >= 1, got {maxsize}")
        self._items: collections.deque[T] = collections.deque()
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

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)

    def put(self, item: T) -> T | None:
        """Append ``item``; return the evicted oldest item, if any."""
        with self._cond:
            evicted = None
            if len(self._items) >= self._maxsize:
                evicted = self._items.popleft()
                self._dropped += 1
            self._items.append(item)
            self._put += 1
            self._cond.notify()
            return evicted

    def get(self, timeout_s: float | None = None) -> T | None:
        """Oldest item, waiting up to ``timeout_s``; ``None`` on timeout or once closed and empty."""
        with self._cond:
            if not self._items and not self._closed:
                self._cond.wait(timeout_s)
            if self._items:
                return self._items.popleft()
            return None

    def clear(self) -> int:
        """Discard all queued items (not counted as drops); return how many were discarded."""
        with self._cond:
            count = len(self._items)
            self._items.clear()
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
