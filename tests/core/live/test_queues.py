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


def test_side_lane_waits_behind_every_main_item() -> None:
    q: DropOldestQueue[int] = DropOldestQueue(2, side_size=2)
    assert [q.put_side(s) for s in ("a", "b", "c")] == [None, None, "a"]
    q.put(1)
    q.put(2)
    assert q.side_dropped == 1 and q.dropped == 0 and len(q) == 2  # len counts the main lane
    assert [q.get_any(0), q.get_any(0), q.get_any(0)] == [(1, False), (2, False), ("b", True)]
    q.put(3)
    assert q.get_any(0) == (3, False) and q.get_any(0) == ("c", True) and q.get_any(0) is None
    q.put(4)
    q.put_side("d")
    assert q.clear() == 1 and q.get_any(0) is None  # both lanes cleared


def test_a_side_item_wakes_the_worker_and_a_queue_without_the_lane_refuses_one() -> None:
    q: DropOldestQueue[int] = DropOldestQueue(1, side_size=1)
    threading.Timer(0.05, q.put_side, args=("s",)).start()
    assert q.get_any(timeout_s=5.0) == ("s", True)
    with pytest.raises(ValueError, match="no side lane"):
        DropOldestQueue(1).put_side("s")
    with pytest.raises(ValueError, match="side_size"):
        DropOldestQueue(1, side_size=-1)
