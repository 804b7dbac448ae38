"""DropOldestQueue: bounded, evicts the oldest, counts drops, wakes waiters."""

from __future__ import annotations

import threading

import pytest

from skillformer_core.live.queues import DropOldestQueue


def test_drop_oldest_and_counts() -> None:
    q: DropOldestQueue[int] = DropOldestQueue(3)
    assert [q.put(i) for i in range(5)] == [None, None, None, 0, 1]
    assert q.dropped == 2 and q.total_put == 5 and len(q) == 3
    assert [q.get(0), q.get(0), q.get(0), q.get(0)] == [2, 3, 4, None]


def test_get_waits_for_a_producer_and_close_wakes() -> None:
    q: DropOldestQueue[str] = DropOldestQueue(1)
    threading.Timer(0.05, q.put, args=("x",)).start()
    assert q.get(timeout_s=5.0) == "x"
    threading.Timer(0.05, q.close).start()
    assert q.get(timeout_s=5.0) is None and q.closed


def test_invalid_size() -> None:
    with pytest.raises(ValueError, match="maxsize"):
        DropOldestQueue(0)
