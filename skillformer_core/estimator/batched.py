"""Event selection for stage-2 training: which windows the current predictor would retain (Sec. 3.5).

The rule is the online estimator's in oracle mode (:mod:`skillformer_core.estimator.online`): the annotated
active skill ``a_t`` is judged at every tick; the first tick of a contiguous run of the same annotated
skill with ``|p_t^a| >= tau_a`` is an event; its window (ending at that tick) enters the LastK memory
and is usable from the next tick; later ticks of the same run do not fire again. The predictor runs
causally with the memory its own events build, exactly as :func:`skillformer_core.estimator.online.run_episode`
with ``active_source="oracle"`` would.

Running the online estimator tick by tick costs one Python step and S skill queries per tick. This is a
batched equivalent that gives the same events (``tests/core/estimator/test_batched.py`` compares them):

1. every frame of the episode is encoded once, in large batches (the encoders are per-frame);
2. windows are gathers of those tokens (:func:`~skillformer_core.estimator.windows.window_indices_batch`);
3. the memory only changes at an event, and a run fires at most once, so all ticks of one run are
   fused in one batch with the memory as it stands at the run's start, querying only the active
   skill; the first crossing tick (if any) is the run's event and updates the memory for the next run.

So an episode costs T frame encodings per stream and at most T single-skill fusions, in a handful of
batched calls.

:func:`select_episode_events` with ``active_source="tracker"`` gives the events of the deployed estimator
instead (``run_episode`` with ``active_source="tracker"``): the active skill is the
:class:`~skillformer_core.estimator.tracker.SkillTracker`'s, moved along the task graph by these very events, so a
late event delays every later skill exactly as it does live. The batching is the same: between two
events the active skill and the memory are fixed, so the ticks up to the next event are fused in chunks
querying the active skill (and, when the task sets ``successor_evidence``, its successors). With the
task's ``confirm_level``, a discrete or conditional skill's window is retained at its event and the tracker
stays in it until the confirmation, as online.

Numerics: batched kernels may differ from single-frame ones in the last float bits; a tick whose progress sits within ~1e-6 of its threshold could flip. That is far below anything
training depends on.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from ..errors import ModelError
from .memory import EventMemory, event_tagger, is_event
from ..tasks import ProgressType, TaskSpec
from .tracker import SkillTracker
from .windows import window_indices_batch
from ..recordings.dataset import episode_stream
from ..model.inputs import frames_to_tensor, prepare_frames

__all__ = ["ACTIVE_SOURCES", "SelectedEvent", "EpisodeTokens", "active_runs", "encode_episode", "window_tokens",
           "select_episode_events"]

#: Where the active skill of event selection comes from: the annotation (the paper's protocol) or the
#: skill tracker fed by the selected events themselves (as deployed).
ACTIVE_SOURCES = ("oracle", "tracker")


@dataclass(frozen=True)
class SelectedEvent:
    """One event found by the predictor: the window ending at ``tick`` is retained."""

    tick: int
    skill_index: int
    outcome: int  # +1, or -1 for a failed conditional skill
    progress: float  # the active skill's progress that triggered it
    #: "threshold" (the paper's rule), "successor" (the tracker's successor evidence), "plateau" (a stalled
    #: continuous skill) or "revision" (a conditional skill's revised outcome, whose window replaces its
    #: first event's: that one is not listed); all but the first tracker mode only
    trigger: str = "threshold"

    def to_dict(self) -> dict[str, Any]:
        return {"tick": self.tick, "skill_index": self.skill_index, "outcome": self.outcome,
                "progress": self.progress, "trigger": self.trigger}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "SelectedEvent":
        return cls(int(data["tick"]), int(data["skill_index"]), int(data["outcome"]), float(data["progress"]),
                   str(data.get("trigger", "threshold")))


def active_runs(active: np.ndarray) -> list[tuple[int, int, int]]:
    """``(start, end, skill)`` of each maximal stretch of ticks with the same annotated active skill
    (online's "_oracle_run"), in order; stretches with no active skill (-1) are left out."""
    change = np.flatnonzero(np.diff(active)) + 1
    starts = np.concatenate([[0], change]).astype(np.int64)
    ends = np.concatenate([change, [active.size]]).astype(np.int64)
    return [(int(a), int(b), int(active[a])) for a, b in zip(starts, ends) if active.size and active[a] >= 0]


@dataclass(frozen=True)
class EpisodeTokens:
    """Per-frame tokens of a whole episode: ``(T, d)`` per stream (tactile ``None`` without touch)."""

    rgb: Tensor
    tactile_left: Tensor | None
    tactile_right: Tensor | None


def _model_config(model: torch.nn.Module) -> Any:
    config = getattr(model, "config", None)
    if config is None:
        raise ModelError(f"model {type(model).__name__} has no .config")
    return config


@torch.inference_mode()
def encode_episode(model: torch.nn.Module, episode: Any, batch_frames: int = 256,
                   features: dict[str, Tensor] | None = None) -> EpisodeTokens:
    """Encode every frame of ``episode`` once (RGB, and both tactile sensors with the shared encoder).

    Frames are prepared as the online estimator prepares them; the FAF encoder gets each sensor's first
    frame of the episode as its no-contact background, as online. ``features`` maps a stream name to the
    cached ``(T, F)`` output of its *frozen* encoder: only the projection runs for such a stream.
    """
    config = _model_config(model)
    device = next(model.parameters()).device
    dtype = next(model.parameters()).dtype
    num_ticks = int(episode.num_ticks)
    features = features or {}

    def run(stream: str, size: tuple[int, int], encode) -> Tensor:
        if stream in features:
            projection = model.rgb_proj if stream == "rgb" else model.tactile_proj
            return projection(features[stream].to(device=device, dtype=dtype))  # (T, d)
        array = episode_stream(episode, stream)
        parts = []
        for start in range(0, num_ticks, batch_frames):
            frames = prepare_frames(np.asarray(array[start : start + batch_frames]), size)
            parts.append(encode(frames_to_tensor(frames, device, dtype)))  # (n, d)
        return torch.cat(parts)  # (T, d)

    rgb = run("rgb", tuple(config.rgb_encoder.image_size), model.encode_rgb)
    if not config.use_tactile:
        return EpisodeTokens(rgb, None, None)
    size = tuple(config.tactile_encoder.image_size)
    tokens = []
    for stream in ("tactile_left", "tactile_right"):
        if getattr(model, "tactile_needs_background", False):
            first = frames_to_tensor(prepare_frames(np.asarray(episode_stream(episode, stream)[:1]), size),
                                     device, dtype)  # (1, 3, h, w)
            tokens.append(run(stream, size, lambda x, bg=first: model.encode_tactile(x, background=bg)))
        else:
            tokens.append(run(stream, size, model.encode_tactile))
    return EpisodeTokens(rgb, tokens[0], tokens[1])


def window_tokens(tokens: EpisodeTokens, ticks: np.ndarray, config: Any):
    """WindowTokens ``(n, H_m, d)`` of the windows ending at ``ticks``."""
    from ..model import WindowTokens

    device = tokens.rgb.device
    rgb_idx = torch.as_tensor(window_indices_batch(ticks, config.rgb_horizon, config.rgb_stride), device=device)
    rgb = tokens.rgb[rgb_idx]  # (n, H_rgb, d)
    if tokens.tactile_left is None or tokens.tactile_right is None:
        return WindowTokens(rgb)
    tac_idx = torch.as_tensor(
        window_indices_batch(ticks, config.tactile_horizon, config.tactile_stride), device=device
    )
    return WindowTokens(rgb, tokens.tactile_left[tac_idx], tokens.tactile_right[tac_idx])  # (n, H_tac, d)


@torch.inference_mode()
def select_episode_events(
    model: torch.nn.Module,
    task: TaskSpec,
    episode: Any,
    skill_embeddings: Tensor,
    capacity: int,
    chunk: int = 512,
    tokens: EpisodeTokens | None = None,
    features: dict[str, Tensor] | None = None,
    active_source: str = "oracle",
) -> list[SelectedEvent]:
    """Events of one episode, in tick order, under the oracle active skill (``episode.active``) or, with
    ``active_source="tracker"``, under the skill tracker's.

    ``skill_embeddings (S, E)`` in ``task.skill_names`` order; ``capacity`` is K of the memory the
    model runs with (0: no memory, events are still detected). The model must be in eval mode.
    ``features``: cached frozen-encoder features per stream (see :func:`encode_episode`).
    Raises :class:`ModelError` for embeddings of the wrong shape, an unknown ``active_source`` or
    non-finite progress.
    """
    config = _model_config(model)
    if skill_embeddings.ndim != 2 or skill_embeddings.shape[0] != task.num_skills:
        raise ModelError(f"skill_embeddings must be ({task.num_skills}, E), got {tuple(skill_embeddings.shape)}")
    if active_source not in ACTIVE_SOURCES:
        raise ModelError(f"active_source must be one of {', '.join(ACTIVE_SOURCES)}, got {active_source!r}")
    if tokens is None:
        tokens = encode_episode(model, episode, features=features)
    device = tokens.rgb.device
    embeddings = skill_embeddings.to(device=device, dtype=tokens.rgb.dtype)
    if active_source == "tracker":
        return _tracker_events(model, task, episode, embeddings, capacity, chunk, tokens, config)
    active = np.asarray(episode.active, dtype=np.int64)
    num_ticks = int(episode.num_ticks)
    if active.shape != (num_ticks,):
        raise ModelError(
            f"episode {getattr(episode, 'episode', '?')!r}: active must be ({num_ticks},), got {active.shape}"
        )
    thresholds = np.asarray(task.thresholds(), dtype=np.float64)
    conditional = np.array([s.progress_type is ProgressType.CONDITIONAL for s in task.skills])
    memory = EventMemory(capacity, tagger=event_tagger(model, embeddings))
    events: list[SelectedEvent] = []
    for start, end, skill in active_runs(active):
        for lo in range(start, end, chunk):
            ticks = np.arange(lo, min(lo + chunk, end), dtype=np.int64)
            current = window_tokens(tokens, ticks, config)
            memory_tokens = memory.tokens(like=window_tokens(tokens, ticks[:1], config)) if capacity > 0 else None
            query = embeddings[skill].unsqueeze(0).expand(len(ticks), -1)  # (n, E)
            progress = model.fuse(current, memory_tokens, query).float().cpu().numpy()  # (n,)
            if not np.isfinite(progress).all():
                raise ModelError(f"episode {getattr(episode, 'episode', '?')!r}: non-finite progress in ticks "
                                 f"{int(ticks[0])}..{int(ticks[-1])}")
            threshold = float(thresholds[skill])
            fired = [i for i, value in enumerate(progress) if is_event(value, threshold)]  # online's rule
            if not fired:
                continue
            i = fired[0]
            value = float(progress[i])
            tick = int(ticks[i])
            outcome = -1 if (conditional[skill] and value < 0) else 1
            memory.add(window_tokens(tokens, ticks[i : i + 1], config), tick=tick, stamp_ns=0, skill_index=skill,
                       outcome=outcome, progress=value)
            events.append(SelectedEvent(tick, skill, outcome, value))
            break  # one event per run
    return events


def _tracker_events(model: torch.nn.Module, task: TaskSpec, episode: Any, embeddings: Tensor, capacity: int,
                    chunk: int, tokens: EpisodeTokens, config: Any) -> list[SelectedEvent]:
    """:func:`select_episode_events` under the skill tracker (online's ``_detect`` in tracker mode)."""
    num_ticks = int(episode.num_ticks)
    thresholds = np.asarray(task.thresholds(), dtype=np.float64)
    conditional = np.array([s.progress_type is ProgressType.CONDITIONAL for s in task.skills])
    tracker = SkillTracker(task)
    memory = EventMemory(capacity, tagger=event_tagger(model, embeddings))
    events: list[SelectedEvent] = []
    # Every event restarts the fusion at the next tick with the new memory and skill, so what a stretch
    # fused past its event is wasted: short stretches that double while nothing fires (an episode of T
    # ticks and E events costs about T + E * 32 single-skill fusions, not E * T).
    stretch = min(32, chunk)
    t = 0
    while t < num_ticks and tracker.active_index is not None:
        skill = int(tracker.active_index)
        spec = task.skills[skill]
        # The skills whose progress this stretch needs: the active one, and its successors when the
        # tracker may end it on their evidence.
        queried = [skill]
        if task.successor_evidence is not None:
            for outcome in ((1, -1) if conditional[skill] else (1,)):
                name = spec.successor(outcome)
                if name is not None and task.index(name) not in queried:
                    queried.append(task.index(name))
        revisable = tracker.revisable  # a conditional skill whose outcome this stretch may revise
        if revisable is not None and revisable not in queried:
            queried.append(revisable)
        ticks = np.arange(t, min(t + stretch, num_ticks), dtype=np.int64)
        current = window_tokens(tokens, ticks, config)
        memory_tokens = memory.tokens(like=window_tokens(tokens, ticks[:1], config)) if capacity > 0 else None
        values = np.empty((len(queried), len(ticks)), dtype=np.float64)
        for row, index in enumerate(queried):
            query = embeddings[index].unsqueeze(0).expand(len(ticks), -1)  # (n, E)
            values[row] = model.fuse(current, memory_tokens, query).float().cpu().numpy()
        if not np.isfinite(values).all():
            raise ModelError(f"episode {getattr(episode, 'episode', '?')!r}: non-finite progress in ticks "
                             f"{int(ticks[0])}..{int(ticks[-1])}")
        threshold = float(thresholds[skill])
        fired: tuple[int, int, str] | None = None  # (position in ticks, outcome, trigger)
        full = np.zeros(task.num_skills, dtype=np.float64)
        for i in range(len(ticks)):
            value = float(values[0, i])
            full[queried] = values[:, i]
            if tracker.held is not None:  # the skill's window is retained; only its confirmation moves on
                confirmed = tracker.confirmation(value)
                if confirmed is not None:
                    fired = (i, confirmed, "confirm")
                    break
                continue
            revised = tracker.revision(full)
            if revised is not None:
                fired = (i, revised[1], "revision")
                break
            if tracker.threshold_allowed(value) and is_event(value, threshold):
                outcome = -1 if (conditional[skill] and value < 0) else 1
                fired = (i, outcome, "hold" if tracker.holds(skill) else "threshold")
                break
            found = tracker.successor_evidence(full)
            if found is not None:
                fired = (i, found[0], "successor")
                break
            if tracker.plateau(value):
                fired = (i, 1, "plateau")
                break
        if fired is None:
            t = int(ticks[-1]) + 1
            stretch = min(2 * stretch, chunk)
            continue
        i, outcome, trigger = fired
        tick = int(ticks[i])
        value = float(values[0, i])
        if trigger == "confirm":
            held_outcome = tracker.held[1]
            tracker.on_event(skill, outcome)
            if outcome == held_outcome:  # the window retained when the event was held stays
                t = tick + 1
                stretch = min(32, chunk)
                continue
            _drop_newest(memory, events, skill)  # confirmed the other way: this tick's window replaces it
            trigger = "threshold"
        elif trigger == "hold":  # retained now, the tracker stays in the skill until it is confirmed
            tracker.hold(skill, outcome)
            trigger = "threshold"
        elif trigger == "revision":  # the conditional skill's event again; its first window given up
            skill = int(revisable)
            value = float(full[skill])
            _drop_newest(memory, events, skill)
            tracker.on_revision()
        else:
            tracker.on_event(skill, outcome)
        memory.add(window_tokens(tokens, ticks[i : i + 1], config), tick=tick, stamp_ns=0, skill_index=skill,
                   outcome=outcome, progress=value)
        events.append(SelectedEvent(tick, skill, outcome, value, trigger))
        t = tick + 1
        stretch = min(32, chunk)
    return events


def _drop_newest(memory: EventMemory, events: list[SelectedEvent], skill: int) -> None:
    """Give up ``skill``'s newest retained window: a later one of the same skill replaces it (the selection
    lists retained windows)."""
    memory.discard_newest(skill)
    if events and events[-1].skill_index == skill:
        events.pop()
