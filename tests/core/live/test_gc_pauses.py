"""Tests of the garbage-collector pause telemetry and the start-up freeze."""

from __future__ import annotations

import gc

from skillformer_core.live.gc_pauses import GcPauses, freeze_startup_objects


def test_every_collection_is_counted_by_generation_with_its_pause() -> None:
    with GcPauses() as pauses:
        before = pauses.stats()
        assert before.collections == (0, 0, 0) and before.max_pause_ms == (0.0, 0.0, 0.0)
        gc.collect(2)
        gc.collect(2)
        gc.collect(0)
        stats = pauses.stats()
    assert stats.collections[2] == 2 and stats.collections[0] >= 1
    assert stats.max_pause_ms[2] > 0.0
    values = stats.diagnostic_values()
    assert values["gc.full_collections"] == "2" and float(values["gc.full_max_pause_ms"]) > 0.0
    # Stopped: no longer counted, and the callback is gone.
    gc.collect(2)
    assert pauses.stats().collections[2] == 2
    assert pauses._callback not in gc.callbacks


def test_freezing_moves_the_live_objects_out_of_the_collectors_walk() -> None:
    try:
        frozen = freeze_startup_objects()
        assert frozen == gc.get_freeze_count() > 1000  # this process holds pytest, numpy, ...
        kept = [object() for _ in range(10)]
        assert gc.get_freeze_count() == frozen  # new objects are collected as ever
        with GcPauses() as pauses:
            gc.collect(2)
        assert pauses.stats().frozen == frozen and kept
    finally:
        gc.unfreeze()
    assert gc.get_freeze_count() == 0
