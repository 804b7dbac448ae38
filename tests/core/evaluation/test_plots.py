"""Tests of the per-episode progress figure."""

from __future__ import annotations

import numpy as np
import pytest

from skillformer_core.errors import ConfigError
from skillformer_core.estimator.online import EventRecord
from skillformer_core.evaluation.plots import active_spans, plot_episode


def test_active_spans_are_half_open_runs() -> None:
    active = np.array([-1, 0, 0, 1, 0, 0, 0, -1, 2])
    assert active_spans(active, 0) == [(1, 3), (4, 7)]
    assert active_spans(active, 2) == [(8, 9)]
    assert active_spans(active, 3) == []


def test_plot_episode_writes_a_png(tmp_path) -> None:
    t = np.linspace(0, 1, 30, dtype=np.float32)
    progress = np.stack([t, -t], axis=1)
    event = EventRecord(skill="inspect", skill_index=1, outcome=-1, progress=-0.3, threshold=0.25, tick=9,
                        stamp_ns=0, source="tracker", next_skill=None, retained_tick=9, window_start_ns=0,
                        window_end_ns=0, memory_slot=0, memory_size=1)
    path = plot_episode(tmp_path / "sub" / "ep.png", "ep", ["reach", "inspect"], progress, progress,
                        np.array([0] * 10 + [1] * 20), [event])
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5_000
    with pytest.raises(ConfigError, match="must be"):
        plot_episode(tmp_path / "bad.png", "ep", ["reach"], progress, progress, np.zeros(30))
