"""Event selection for stage-2 training: which windows the current predictor would retain (Sec. 3.5).

The selection itself is the estimator's batched equivalent of the online rule
(:func:`skillformer_core.estimator.batched.select_episode_events`, tested equal to the online estimator
tick for tick); this module runs it over a training set and supplies the teacher-forced alternative,
:func:`annotated_events`.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import torch
from torch import Tensor

from ..estimator.batched import SelectedEvent, active_runs, select_episode_events
from ..tasks import ProgressType, TaskSpec

__all__ = ["select_events", "annotated_events", "replace_early_events"]


def select_events(
    model: torch.nn.Module,
    task: TaskSpec,
    episodes: Sequence[Any],
    skill_embeddings: Tensor,
    capacity: int,
    progress_callback: Any = None,
    features: Sequence[dict[str, Tensor]] | None = None,
    active_source: str = "oracle",
) -> list[list[SelectedEvent]]:
    """:func:`select_episode_events` for every episode (model switched to eval mode and back).

    ``features[e]``: episode e's cached frozen-encoder features per stream, if any.
    """
    was_training = model.training
    model.eval()
    try:
        out = []
        for e, episode in enumerate(episodes):
            out.append(select_episode_events(model, task, episode, skill_embeddings, capacity,
                                             features=None if features is None else features[e],
                                             active_source=active_source))
            if progress_callback is not None:
                progress_callback()
        return out
    finally:
        model.train(was_training)


def _annotated_run_events(task: TaskSpec, episode: Any) -> list[tuple[int, int, int, SelectedEvent | None]]:
    """``(start, end, skill, event)`` per annotated run: the event the rule finds on its targets, if any."""
    active = np.asarray(episode.active, dtype=np.int64)
    targets = np.asarray(episode.targets, dtype=np.float64)
    thresholds = np.asarray(task.thresholds(), dtype=np.float64)
    conditional = np.array([s.progress_type is ProgressType.CONDITIONAL for s in task.skills])
    runs: list[tuple[int, int, int, SelectedEvent | None]] = []
    for start, end, skill in active_runs(active):
        values = targets[start:end, skill]
        fired = np.flatnonzero(np.abs(values) >= thresholds[skill])
        event = None
        if fired.size:
            value = float(values[fired[0]])
            outcome = -1 if (conditional[skill] and value < 0) else 1
            event = SelectedEvent(int(start + fired[0]), skill, outcome, value)
        runs.append((start, end, skill, event))
    return runs


def annotated_events(task: TaskSpec, episode: Any) -> list[SelectedEvent]:
    """The events a perfect predictor would give: the paper's rule applied to the annotated targets.

    For every run of the annotated active skill ``a``, the first tick with ``|p_t^a| >= tau_a`` of the
    *target* curve (continuous: 95% of the way; discrete / conditional: the ramp's first tick at or above
    0.25) -- what stage 2 trains with under ``stage2_events: annotated`` (teacher forcing of the memory).
    """
    return [event for _, _, _, event in _annotated_run_events(task, episode) if event is not None]


def replace_early_events(task: TaskSpec, episode: Any, events: Sequence[SelectedEvent],
                         max_lead: int) -> tuple[list[SelectedEvent], int]:
    """``events`` with each one that fired more than ``max_lead`` ticks before the annotated event of the
    annotated instance of its skill it fired in replaced by that annotated event; and how many were.

    An event outside any annotated instance of its skill (the tracker's active skill can differ from the
    annotation) or in an instance whose targets never reach the threshold is kept as it is.
    """
    runs = [(start, end, skill, event) for start, end, skill, event in _annotated_run_events(task, episode)
            if event is not None]
    out: list[SelectedEvent] = []
    replaced = 0
    for ev in events:
        hit = next((event for start, end, skill, event in runs
                    if skill == ev.skill_index and start <= ev.tick < end), None)
        if hit is not None and ev.tick < hit.tick - max_lead:
            out.append(hit)
            replaced += 1
        else:
            out.append(ev)
    return sorted(out, key=lambda e: e.tick), replaced
