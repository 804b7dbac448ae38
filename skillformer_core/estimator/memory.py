"""Sparse event memory: the encoded observation windows at which earlier skills ended (paper, Sec. 3.4).

When an event is detected at tick ``t`` (the active skill's ``|p_hat| >= tau``), the window ending at
``t`` is appended and only the ``K`` most recent windows are kept, in chronological order::

    M_{t+1} = LastK(M_t || O_t^event)

The memory holds the windows' *encoded tokens* (what the fusion consumes), never images: a retained
window costs ``(H_rgb + 2 H_tac) * d`` floats and re-encoding is never needed. A window stored at tick
``t`` is only usable from ``t + 1`` (detection at ``t`` uses ``M_t``); the online estimator enforces
that by inserting after the tick's outputs are computed.

Layout of the tensors given to the model (:func:`stack_memory`, also used by training so both agree):
slot ``k`` holds the ``k``-th oldest retained window, slots ``len .. K-1`` are all-zero features (the
model's "empty slot" input, the same zeros the warm-up stage trains with). Per modality the memory is
``(1, K, H_m, d)``.

This module is torch-agnostic in its types: a window is any object with ``rgb``, ``tactile_left`` and
``tactile_right`` tensor attributes (the model package's ``WindowTokens``; a field may be ``None`` for a
model without that modality), and results are built with the same type.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence, TypeVar

import numpy as np
import torch

from ..errors import ConfigError, ModelError
from ..streams import STREAMS

__all__ = [
    "TOKEN_FIELDS",
    "MemoryEntry",
    "EventMemory",
    "is_event",
    "stack_memory",
    "retained_ticks",
    "memory_schedule",
    "memory_capacity_for",
    "EventTagger",
    "event_tagger",
]

#: Per-modality token fields of a window, in the model's order.
TOKEN_FIELDS = STREAMS  # one token tensor per stream

W = TypeVar("W")


def is_event(progress: float, threshold: float) -> bool:
    """The paper's event rule ``|p| >= tau``: success (+) and failure (-) outcomes both trigger."""
    return abs(float(progress)) >= float(threshold)


@dataclass(frozen=True)
class MemoryEntry:
    """Bookkeeping of one retained window (its tokens live in :class:`EventMemory`)."""

    tick: int  # tick of the window's newest frame
    stamp_ns: int  # stamp of that tick
    skill_index: int  # the skill whose event retained it
    outcome: int  # +1 / -1
    progress: float  # the progress that triggered the event


def _window_field(window: Any, name: str) -> torch.Tensor | None:
    try:
        value = getattr(window, name)
    except AttributeError:
        raise ModelError(f"event memory: window {type(window).__name__} has no field {name!r}") from None
    if value is None:
        return None
    if not isinstance(value, torch.Tensor):
        raise ModelError(f"event memory: window.{name} must be a tensor, got {type(value).__name__}")
    return value


def _single(value: torch.Tensor, name: str) -> torch.Tensor:
    """``(H, d)`` from a window field given as ``(H, d)`` or ``(1, H, d)``."""
    if value.dim() == 3 and value.shape[0] == 1:
        value = value[0]  # (1, H, d) -> (H, d)
    if value.dim() != 2:
        raise ModelError(f"event memory: window.{name} must be (H, d) or (1, H, d), got {tuple(value.shape)}")
    return value


def stack_memory(windows: Sequence[W], capacity: int, like: W) -> W:
    """Memory tokens ``(1, K, H_m, d)`` per modality of ``windows`` (oldest first), zero-filled to ``K``.

    ``like`` is a current window ``(1, H_m, d)`` (or ``(H_m, d)``) giving the shapes, dtype and device;
    each of ``windows`` must match it. At most ``capacity`` windows; ``capacity`` must be >= 1.
    """
    if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
        raise ConfigError(f"memory capacity must be an integer >= 1 to build tokens, got {capacity!r}")
    if len(windows) > capacity:
        raise ModelError(f"event memory: {len(windows)} windows exceed capacity {capacity}")
    fields: dict[str, torch.Tensor | None] = {}
    for name in TOKEN_FIELDS:
        template = _window_field(like, name)
        if template is None:
            fields[name] = None
            continue
        template = _single(template, name)  # (H, d)
        slots = template.new_zeros((1, capacity) + tuple(template.shape))  # (1, K, H, d)
        for k, window in enumerate(windows):
            value = _window_field(window, name)
            if value is None:
                raise ModelError(f"event memory: retained window {k} has no {name!r} tokens")
            value = _single(value, name)
            if value.shape != template.shape:
                raise ModelError(
                    f"event memory: retained window {k} {name} shape {tuple(value.shape)} != "
                    f"current {tuple(template.shape)}"
                )
            slots[0, k] = value
        fields[name] = slots
    return type(like)(**fields)  # type: ignore[call-arg]


#: ``(window, skill_index, outcome) -> window``: what a retained window becomes in the memory.
EventTagger = Callable[[Any, int, int], Any]


def event_tagger(model: Any, skill_embeddings: torch.Tensor) -> EventTagger | None:
    """The tagger of a model with ``ModelConfig.memory_event_tags`` (``None`` for any other model): every
    token of a retained window plus ``model.event_tag`` of the event's skill (its row of
    ``skill_embeddings (S, E)``) and outcome. The model's current weights are read at every retention, so
    a model in training tags with the weights it has then. Training adds the same tags to the windows it
    gathers by tick (``skillformer_core.training.batches``)."""
    if not getattr(model, "has_event_tags", False):
        return None

    def tag(window: Any, skill_index: int, outcome: int) -> Any:
        with torch.no_grad():
            value = model.event_tag(skill_embeddings[int(skill_index)],
                                    torch.tensor(float(outcome), device=skill_embeddings.device))  # (d,)
        fields = {}
        for name in TOKEN_FIELDS:
            tokens = _window_field(window, name)
            fields[name] = None if tokens is None else tokens + value.to(tokens.dtype)
        return type(window)(**fields)

    return tag


class EventMemory:
    """LastK of retained windows in chronological order; holds encoded tokens only.

    ``tagger`` (:func:`event_tagger`) changes each window as it is retained (a model's event tags);
    ``None``: windows are kept as given."""

    def __init__(self, capacity: int, tagger: EventTagger | None = None) -> None:
        if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 0:
            raise ConfigError(f"EventMemory.capacity must be an integer >= 0, got {capacity!r}")
        self._capacity = capacity
        self._tagger = tagger
        self._windows: list[Any] = []
        self._entries: list[MemoryEntry] = []
        self._cache: Any = None  # stacked tokens, rebuilt only when the memory changes (events are rare)

    @property
    def capacity(self) -> int:
        return self._capacity

    @property
    def events(self) -> tuple[MemoryEntry, ...]:
        """The retained entries, oldest first."""
        return tuple(self._entries)

    @property
    def windows(self) -> tuple[Any, ...]:
        """The retained windows (``(H_m, d)`` per field), oldest first."""
        return tuple(self._windows)

    def __len__(self) -> int:
        return len(self._entries)

    def add(
        self,
        window: Any,
        tick: int,
        stamp_ns: int,
        skill_index: int,
        outcome: int,
        progress: float,
    ) -> int | None:
        """Append a window (dropping the oldest beyond capacity); return its slot, ``None`` if K = 0.

        The tokens are detached and copied, so later in-place changes of the caller's buffers (the
        online ring buffers are overwritten every tick) cannot alter what was retained.
        """
        if outcome not in (1, -1):
            raise ModelError(f"event memory: outcome must be +1 or -1, got {outcome!r}")
        if self._capacity == 0:
            return None
        if self._entries and tick < self._entries[-1].tick:
            raise ModelError(
                f"event memory: window at tick {tick} is older than the last retained one "
                f"(tick {self._entries[-1].tick}); the memory is chronological"
            )
        if self._tagger is not None:
            window = self._tagger(window, int(skill_index), int(outcome))
        fields = {}
        for name in TOKEN_FIELDS:
            value = _window_field(window, name)
            fields[name] = None if value is None else _single(value, name).detach().clone()
        self._windows.append(type(window)(**fields))
        self._entries.append(MemoryEntry(int(tick), int(stamp_ns), int(skill_index), int(outcome), float(progress)))
        if len(self._entries) > self._capacity:
            del self._windows[0], self._entries[0]
        self._cache = None
        return len(self._entries) - 1

    def discard_newest(self, skill_index: int) -> bool:
        """Drop the newest retained window if skill ``skill_index``'s event retained it (a revised event's
        window gives way to the revision's); return whether one was dropped."""
        if not self._entries or self._entries[-1].skill_index != int(skill_index):
            return False
        del self._windows[-1], self._entries[-1]
        self._cache = None
        return True

    def tokens(self, like: Any) -> Any:
        """Memory tokens ``(1, K, H_m, d)`` shaped like the current window ``like``; ``None`` if K = 0."""
        if self._capacity == 0:
            return None
        if self._cache is None:
            self._cache = stack_memory(self._windows, self._capacity, like)
        return self._cache

    def clear(self) -> None:
        self._windows.clear()
        self._entries.clear()
        self._cache = None


def retained_ticks(event_ticks: Sequence[int] | np.ndarray, t: int, capacity: int) -> np.ndarray:
    """Ticks of the windows in memory at tick ``t``: the last ``capacity`` events strictly before ``t``.

    ``event_ticks`` are the (retained window) ticks of an episode's events in chronological order. An
    event at ``t`` itself is not yet usable, as in the online estimator.
    """
    ticks = np.asarray(event_ticks, dtype=np.int64)
    if capacity <= 0:
        return ticks[:0]
    usable = ticks[ticks < t]
    return usable[-capacity:]


def memory_schedule(event_ticks: Sequence[int] | np.ndarray, num_ticks: int, capacity: int,
                    values: Sequence[int] | np.ndarray | None = None) -> np.ndarray:
    """For every tick ``0..num_ticks-1``, the retained window ticks ``(T, K)`` oldest first, -1 = empty.

    Row ``t`` equals :func:`retained_ticks` at ``t`` left-aligned and padded with -1: the slot layout of
    :func:`stack_memory`, so training can gather memory windows by tick. With ``values`` (one integer per
    event) the slots hold the values of the events in them instead of their ticks (-1 = empty): e.g. the
    skill of each retained window, in the same layout.
    """
    ticks = np.asarray(event_ticks, dtype=np.int64)
    if ticks.ndim != 1:
        raise ConfigError(f"event ticks must be 1-D, got shape {ticks.shape}")
    if ticks.size > 1 and (np.diff(ticks) < 0).any():
        raise ConfigError("event ticks must be in chronological order")
    if capacity < 0:
        raise ConfigError(f"memory capacity must be >= 0, got {capacity}")
    source = ticks
    if values is not None:
        source = np.asarray(values, dtype=np.int64)
        if source.shape != ticks.shape:
            raise ConfigError(f"{source.shape[0] if source.ndim else 'scalar'} values for {ticks.size} events")
    out = np.full((num_ticks, capacity), -1, dtype=np.int64)
    if capacity == 0 or ticks.size == 0:
        return out
    # Number of events usable at tick t (events strictly before t).
    count = np.searchsorted(ticks, np.arange(num_ticks, dtype=np.int64), side="left")  # (T,)
    filled = np.minimum(count, capacity)  # (T,)
    first = count - filled  # (T,) index of the oldest retained event
    slot = np.arange(capacity, dtype=np.int64)  # (K,)
    index = first[:, None] + slot[None, :]  # (T, K)
    valid = slot[None, :] < filled[:, None]  # (T, K)
    out[valid] = source[index[valid]]
    return out


def memory_capacity_for(model_config: Any, task: Any) -> int:
    """K a model trains and runs with on ``task``: the task's ``memory_slots``, capped by the model's slots
    (a K=1 ablation checkpoint runs blind search with one slot); 0 for a model without event memory."""
    uses_memory = bool(getattr(model_config, "has_memory", getattr(model_config, "use_memory", False)))
    return min(task.memory_slots, model_config.memory_slots) if uses_memory else 0
