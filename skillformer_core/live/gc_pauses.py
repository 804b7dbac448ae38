"""The Python garbage collector's pauses in a long-running node: measured, and kept short.

A node that has imported torch, onnxruntime and rclpy and loaded a model holds ~170k objects that the cyclic
collector tracks. A full (generation-2) collection walks all of them -- 75 ms on the 2-core machine, three
ticks at 25 Hz -- and the tick loop's temporaries make one due now and then. :func:`freeze_startup_objects`
moves everything alive after start-up into the permanent generation (``gc.freeze``), so later collections
walk only what the running node allocated since; :class:`GcPauses` times every collection through
``gc.callbacks`` so that ``/diagnostics`` can say how often and how long the node stopped for one.
"""

from __future__ import annotations

import gc
import threading
import time
from dataclasses import dataclass
from typing import Any

__all__ = ["GcPauses", "GcStats", "freeze_startup_objects"]


def freeze_startup_objects() -> int:
    """Collect once, then freeze every surviving object (``gc.freeze``); returns how many are frozen."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


@dataclass(frozen=True)
class GcStats:
    """Collections since :class:`GcPauses` was started: per generation, and the longest pause (ms)."""

    collections: tuple[int, int, int]
    max_pause_ms: tuple[float, float, float]
    frozen: int

    def diagnostic_values(self) -> dict[str, str]:
        return {"gc.full_collections": str(self.collections[2]),
                "gc.full_max_pause_ms": f"{self.max_pause_ms[2]:.1f}",
                "gc.young_max_pause_ms": f"{max(self.max_pause_ms[:2]):.1f}",
                "gc.frozen_objects": str(self.frozen)}


class GcPauses:
    """Times every garbage collection of the process while started (a context manager, or start / stop)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._begun: float | None = None
        self._counts = [0, 0, 0]
        self._max_ms = [0.0, 0.0, 0.0]
        self._installed = False

    def _callback(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._begun = time.perf_counter()
            return
        begun, self._begun = self._begun, None
        if begun is None:
            return
        pause_ms = (time.perf_counter() - begun) * 1e3
        generation = min(max(int(info.get("generation", 2)), 0), 2)
        with self._lock:
            self._counts[generation] += 1
            self._max_ms[generation] = max(self._max_ms[generation], pause_ms)

    def start(self) -> "GcPauses":
        if not self._installed:
            gc.callbacks.append(self._callback)
            self._installed = True
        return self

    def stop(self) -> None:
        if self._installed:
            gc.callbacks.remove(self._callback)
            self._installed = False

    def __enter__(self) -> "GcPauses":
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.stop()

    def stats(self) -> GcStats:
        with self._lock:
            return GcStats(tuple(self._counts), tuple(self._max_ms), gc.get_freeze_count())  # type: ignore[arg-type]
