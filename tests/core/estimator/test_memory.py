"""Tests of the event memory: LastK order, capacity, zero slots, the t+1 rule, the training schedule."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pytest
import torch

from skillformer_core.errors import ConfigError, ModelError
from skillformer_core.estimator.memory import EventMemory, is_event, memory_schedule, retained_ticks, stack_memory


class Window(NamedTuple):
    """Stand-in with the WindowTokens fields (the memory only relies on these attributes)."""

    rgb: torch.Tensor | None
    tactile_left: torch.Tensor | None
    tactile_right: torch.Tensor | None


D = 4


def window(value: float, h_rgb: int = 2, h_tac: int = 3) -> Window:
    return Window(
        rgb=torch.full((1, h_rgb, D), value),
        tactile_left=torch.full((1, h_tac, D), value + 0.1),
        tactile_right=torch.full((1, h_tac, D), value + 0.2),
    )


def test_is_event_uses_absolute_progress() -> None:
    assert is_event(0.95, 0.95) and is_event(-0.3, 0.25) and not is_event(0.94, 0.95)


def test_last_k_keeps_most_recent_in_chronological_order() -> None:
    memory = EventMemory(2)
    assert memory.add(window(1.0), tick=10, stamp_ns=100, skill_index=0, outcome=1, progress=0.96) == 0
    assert memory.add(window(2.0), tick=20, stamp_ns=200, skill_index=1, outcome=1, progress=0.97) == 1
    assert memory.add(window(3.0), tick=30, stamp_ns=300, skill_index=2, outcome=-1, progress=-0.5) == 1
    assert len(memory) == 2
    assert [e.tick for e in memory.events] == [20, 30]
    assert memory.events[1].outcome == -1 and memory.events[1].skill_index == 2
    tokens = memory.tokens(like=window(0.0))
    assert tokens.rgb.shape == (1, 2, 2, D) and tokens.tactile_left.shape == (1, 2, 3, D)
    assert torch.all(tokens.rgb[0, 0] == 2.0) and torch.all(tokens.rgb[0, 1] == 3.0)
    assert torch.allclose(tokens.tactile_right[0, 1], torch.tensor(3.2))


def test_empty_slots_are_zero_features_after_the_filled_ones() -> None:
    memory = EventMemory(3)
    empty = memory.tokens(like=window(5.0))
    assert empty.rgb.shape == (1, 3, 2, D) and not empty.rgb.any() and not empty.tactile_left.any()
    memory.add(window(1.0), tick=4, stamp_ns=0, skill_index=0, outcome=1, progress=1.0)
    tokens = memory.tokens(like=window(5.0))
    assert torch.all(tokens.rgb[0, 0] == 1.0) and not tokens.rgb[0, 1:].any()


def test_retained_tokens_are_copies() -> None:
    memory = EventMemory(1)
    w = window(1.0)
    memory.add(w, tick=0, stamp_ns=0, skill_index=0, outcome=1, progress=1.0)
    w.rgb.fill_(9.0)  # the online ring buffer is overwritten in place every tick
    assert torch.all(memory.tokens(like=w).rgb == 1.0)


def test_zero_capacity_and_clear() -> None:
    none = EventMemory(0)
    assert none.add(window(1.0), 0, 0, 0, 1, 1.0) is None and len(none) == 0
    assert none.tokens(like=window(0.0)) is None
    memory = EventMemory(1)
    memory.add(window(1.0), 0, 0, 0, 1, 1.0)
    memory.clear()
    assert len(memory) == 0 and not memory.tokens(like=window(0.0)).rgb.any()


def test_missing_modality_stays_none() -> None:
    memory = EventMemory(2)
    vision = Window(rgb=torch.ones(1, 2, D), tactile_left=None, tactile_right=None)
    memory.add(vision, 0, 0, 0, 1, 1.0)
    tokens = memory.tokens(like=vision)
    assert tokens.tactile_left is None and tokens.rgb.shape == (1, 2, 2, D)


def test_invalid_use_raises() -> None:
    with pytest.raises(ConfigError):
        EventMemory(-1)
    memory = EventMemory(2)
    memory.add(window(1.0), tick=5, stamp_ns=0, skill_index=0, outcome=1, progress=1.0)
    with pytest.raises(ModelError, match="chronological"):
        memory.add(window(1.0), tick=4, stamp_ns=0, skill_index=0, outcome=1, progress=1.0)
    with pytest.raises(ModelError, match="outcome"):
        memory.add(window(1.0), tick=6, stamp_ns=0, skill_index=0, outcome=0, progress=1.0)
    with pytest.raises(ModelError, match="shape"):
        stack_memory([window(1.0, h_tac=4)], 2, like=window(0.0))
    with pytest.raises(ModelError, match="exceed"):
        stack_memory([window(1.0)] * 3, 2, like=window(0.0))


def test_retained_ticks_usable_from_next_tick() -> None:
    events = [3, 8, 9]
    assert retained_ticks(events, 3, 2).tolist() == []  # stored at 3, not usable at 3
    assert retained_ticks(events, 4, 2).tolist() == [3]
    assert retained_ticks(events, 10, 2).tolist() == [8, 9]
    assert retained_ticks(events, 10, 0).tolist() == []


def test_memory_schedule_matches_retained_ticks() -> None:
    events = np.array([3, 8, 9, 15])
    schedule = memory_schedule(events, 20, 3)
    assert schedule.shape == (20, 3)
    for t in range(20):
        expected = retained_ticks(events, t, 3).tolist()
        assert schedule[t].tolist() == expected + [-1] * (3 - len(expected))
    assert memory_schedule(events, 5, 0).shape == (5, 0)
    assert (memory_schedule([], 4, 2) == -1).all()
    with pytest.raises(ConfigError):
        memory_schedule([5, 2], 10, 1)


def test_memory_schedule_of_event_values_has_the_layout_of_the_ticks() -> None:
    events = np.array([3, 8, 9, 15])
    codes = np.array([11, 4, 7, 0])
    ticks, values = memory_schedule(events, 20, 3), memory_schedule(events, 20, 3, values=codes)
    lookup = dict(zip(events.tolist(), codes.tolist()))
    for t in range(20):
        assert values[t].tolist() == [lookup[x] if x >= 0 else -1 for x in ticks[t].tolist()]
    with pytest.raises(ConfigError, match="values"):
        memory_schedule(events, 20, 3, values=codes[:3])


def test_a_tagger_changes_each_window_as_it_is_retained() -> None:
    seen = []

    def tagger(win: Window, skill_index: int, outcome: int) -> Window:
        seen.append((skill_index, outcome))
        return Window(*(None if f is None else f + 10 * skill_index + outcome for f in win))

    memory = EventMemory(2, tagger=tagger)
    memory.add(window(1.0), tick=4, stamp_ns=0, skill_index=2, outcome=-1, progress=-0.3)
    memory.add(window(2.0), tick=6, stamp_ns=0, skill_index=1, outcome=1, progress=0.96)
    assert seen == [(2, -1), (1, 1)]
    tokens = memory.tokens(like=window(0.0))
    torch.testing.assert_close(tokens.rgb[0, 0], torch.full((2, D), 1.0 + 19))
    torch.testing.assert_close(tokens.tactile_right[0, 1], torch.full((3, D), 2.2 + 11))
    assert [e.skill_index for e in memory.events] == [2, 1]  # the bookkeeping is the event's, untagged
