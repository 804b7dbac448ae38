"""Training SkillFormer (and its ablations, FiLM included) on exported episodes (paper, Sec. 3.5).

The loop, top to bottom:

- **Samples.** Each epoch draws ``samples_per_epoch`` (episode, tick, queried skill) triples with the
  alpha rule (:mod:`.sampler`); a distributed run shards them like ``DistributedSampler``.
- **Inputs.** For a batch, the current windows of every modality are
  :func:`~skillformer_core.estimator.windows.window_indices` of the tick; each distinct frame is read once from
  the memory-mapped export and encoded once (:mod:`.frames`), the windows are gathers of those tokens.
  Encoders train end to end with the fusion (their learning rate is ``encoder_lr``; frozen encoders
  have no gradients at all).
- **Loss.** MSE between the predicted progress of the queried skill and its annotated target.
- **Stage 1** (``stage1_epochs``, warm-up): the event slots are in the sequence with all-zero features
  (the same zeros an empty online memory gives), so the model learns from the current window alone.
- **Event selection** (start of stage 2, then every ``event_refresh_every`` epochs): the predictor runs
  causally over every training episode with the annotated active skill and its own event memory, and
  the detected event ticks are kept (:mod:`.events`, equal to ``run_episode(active_source="oracle")``).
- **Stage 2**: the memory of a sample at tick t is the LastK of the windows ending at the selected
  event ticks strictly before t (:func:`~skillformer_core.estimator.memory.memory_schedule`, the layout of the
  online memory), encoded by the current encoders -- without gradients unless ``memory_grad`` (the
  encoders still learn from the current windows; this halves the CPU cost of a stage-2 step).
- **Hard negatives** (``hard_negative_weight``, off by default): every R epochs from R epochs into stage 2,
  the ticks where a discrete / conditional skill is active with target 0 and the model, fed as a training
  step feeds it, already predicts at least ``hard_negative_level`` are drawn more often until the next search.
- **Checkpoints** (the shared loop, :mod:`.base_trainer`): every ``checkpoint_every`` steps and at every
  epoch end, atomically, with the optimizer state, RNG state, the selected events and the hard negatives
  (:mod:`.run_dir`);
  ``resume`` continues bit-identically (tested). The final model goes to ``<out>/model``.

Models without event memory (``use_memory: false``, FiLM) train the same way with no memory input;
``stage1_epochs`` and ``stage2_epochs`` then only add up to the number of epochs.
"""

from __future__ import annotations

import dataclasses
import json
import time
from typing import Any, Sequence

import numpy as np
import torch
from torch import Tensor, nn

from ..errors import CheckpointError, ConfigError
from ..estimator.batched import SelectedEvent
from ..estimator.memory import memory_capacity_for, memory_schedule
from ..recordings.dataset import EpisodeData
from ..tasks import ProgressType, TaskSpec
from .base_trainer import TrainerBase, TrainResult
from .batches import SkillFormerStep, WindowBatcher, event_code
from .config import TrainConfig
from .events import annotated_events, replace_early_events, select_events
from .feature_cache import FrozenFeatures
from .run_dir import atomic_write_text
from .sampler import (TickSampler, TickSamples, epoch_rng, post_terminal_tick_weights, shard_indices,
                      terminal_tick_weights, threshold_tick_weights)

__all__ = ["SkillFormerTrainer", "train"]


def selection_task(task: TaskSpec, thresholds: dict[str, float]) -> TaskSpec:
    """``task`` with the stage-2 selection's own event thresholds (``TrainConfig.selection_thresholds``);
    ConfigError naming a skill the task does not have."""
    if not thresholds:
        return task
    unknown = sorted(set(thresholds) - set(task.skill_names))
    if unknown:
        raise ConfigError(f"selection_thresholds names skill(s) {unknown} that task {task.name!r} does not have; "
                          f"its skills: {', '.join(task.skill_names)}")
    skills = tuple(dataclasses.replace(s, event_threshold=thresholds.get(s.name, s.event_threshold))
                   for s in task.skills)
    return dataclasses.replace(task, skills=skills)


class SkillFormerTrainer(TrainerBase):
    """SkillFormer and its ablations (vision only, no events, h=2, no FAF, K=1) and the FiLM baseline."""

    trainer_kind = "skillformer"

    def __init__(self, config: TrainConfig, **kwargs: Any) -> None:
        if config.model_kind != "skillformer":
            raise ConfigError(f"SkillFormerTrainer needs model.kind 'skillformer', got {config.model_kind!r}")
        super().__init__(config, **kwargs)
        self.selection_task = selection_task(self.task, config.selection_thresholds)
        self.capacity = memory_capacity_for(self.model.config, self.task)
        if self.model.config.has_memory and self.task.memory_slots > self.model.config.memory_slots:
            self._log(f"note: task {self.task.name!r} has K={self.task.memory_slots} but the model has "
                      f"{self.model.config.memory_slots} event slots; training with K={self.capacity}")
        weights = None
        if config.terminal_weight != 1.0 or config.continuous_terminal_weight != 1.0 \
                or config.post_terminal_weight != 1.0:
            terminal = [i for i, skill in enumerate(self.task.skills)
                        if skill.progress_type in (ProgressType.DISCRETE, ProgressType.CONDITIONAL)]
            continuous = [i for i, skill in enumerate(self.task.skills)
                          if skill.progress_type is ProgressType.CONTINUOUS]
            # The first two sets of ticks are disjoint (a tick has one active skill); the post-terminal
            # ticks follow a skill's end and may meet a continuous successor's: the weights multiply.
            weights = [terminal_tick_weights(np.asarray(ep.active), np.asarray(ep.targets), terminal,
                                             config.terminal_weight)
                       * threshold_tick_weights(np.asarray(ep.active), np.asarray(ep.targets), continuous,
                                                self.task.thresholds(), config.continuous_terminal_weight)
                       * post_terminal_tick_weights(np.asarray(ep.active), terminal, config.post_terminal_weight,
                                                    config.post_terminal_ticks)
                       for ep in self.episodes]
        self._base_weights = weights
        self.sampler = self._tick_sampler(weights)
        if config.hard_negative_weight != 1.0 and self.context.distributed:
            raise ConfigError("hard_negative_weight is not supported under DDP; train on one process")
        self.hard_negatives: list[np.ndarray] | None = None
        self.hard_negatives_epoch = -1
        if config.encoder_epochs and self.context.distributed:
            raise ConfigError("encoder_epochs (freezing the encoders mid-run) is not supported under DDP; "
                              "train on one process or set encoder_epochs: 0")
        self.encoders_frozen = False
        self.frozen = self._frozen_features()
        self.batcher = self._batcher()
        self.events: list[list[SelectedEvent]] | None = None
        self.events_epoch = -1
        self.events_replaced = 0
        self._schedules = self._empty_schedules()
        self._event_codes = self._empty_schedules()

    def build_model(self) -> nn.Module:
        from ..model import build_model

        return build_model(self.config.model)

    def build_forward_module(self) -> nn.Module:
        capacity = memory_capacity_for(self.model.config, self.task)
        return SkillFormerStep(self.model, capacity, self.config.memory_grad, self.embedding_table)

    def _batcher(self) -> WindowBatcher:
        return WindowBatcher(self.episodes, self.model.config, self.capacity, self.device,
                             bool(getattr(self.model, "tactile_needs_background", False)), self.frozen)

    def freeze_encoders(self) -> None:
        """Stop training the frame encoders and serve every frame's tokens from cached features
        (``encoder_epochs``). Idempotent; also what a resumed run past the switch does first."""
        if self.encoders_frozen:
            return
        for encoder in (self.model.rgb_encoder, self.model.tactile_encoder):
            if encoder is not None:
                encoder.requires_grad_(False)
                for param in encoder.parameters():
                    param.grad = None
        self.encoders_frozen = True
        self.frozen = self._frozen_features()
        self.batcher = self._batcher()
        self._log(f"encoders frozen after {self.config.encoder_epochs} epochs: the fusion trains from cached "
                  "features")

    def _frozen_features(self) -> dict[str, FrozenFeatures]:
        """Cached features of the frozen encoders (computed once; ``<out>/features/<modality>/``)."""
        model, cfg = self.model, self.model.config
        wanted = []
        if cfg.rgb_encoder.freeze or self.encoders_frozen:
            wanted.append(("rgb", model.rgb_encoder, cfg.rgb_encoder, ("rgb",), False))
        if cfg.use_tactile and (cfg.tactile_encoder.freeze or self.encoders_frozen):
            wanted.append(("tactile", model.tactile_encoder, cfg.tactile_encoder, ("tactile_left", "tactile_right"),
                           bool(getattr(model, "tactile_needs_background", False))))
        out: dict[str, FrozenFeatures] = {}
        for modality, encoder, enc_cfg, streams, background in wanted:
            started = time.perf_counter()

            def build(write: bool) -> FrozenFeatures:
                return FrozenFeatures.build(encoder, enc_cfg.to_dict(), self.episodes, streams,
                                            tuple(enc_cfg.image_size), self.run.features_dir / modality,
                                            self.device, write=write, background=background)

            out[modality] = build(self.context.is_main)
            self.context.barrier()
            if not self.context.is_main:
                out[modality] = build(False)  # rank 0 wrote the cache; read it
            self._log(f"frozen {enc_cfg.kind} {modality} features of {len(self.episodes)} episodes ready in "
                      f"{time.perf_counter() - started:.1f} s")
        return out

    def _episode_features(self, e: int) -> dict[str, Tensor]:
        """Stream name -> ``(T, F)`` cached features of episode ``e`` for the frozen encoders."""
        return {stream: frozen.episode(e, stream) for frozen in self.frozen.values() for stream in frozen.streams}

    # ------------------------------------------------------------------------------ events
    def _empty_schedules(self) -> list[np.ndarray]:
        return [np.full((ep.num_ticks, self.capacity), -1, dtype=np.int64) for ep in self.episodes]

    def selection_due(self, epoch: int) -> bool:
        """Events are (re)selected before the first stage-2 epoch and every R epochs after it."""
        first = self.config.stage1_epochs
        return self.capacity > 0 and epoch >= first and (epoch - first) % self.config.event_refresh_every == 0

    def _set_events(self, events: list[list[SelectedEvent]], epoch: int) -> None:
        self.events = events
        self.events_epoch = epoch
        rng = np.random.default_rng([self.config.seed, epoch, 0x5E1EC7])  # resume: the same draw
        dropout = self.config.event_dropout
        kept = [[ev for ev in episode_events if not (dropout and rng.random() < dropout)] for episode_events in events]
        self._schedules = [memory_schedule([ev.tick for ev in evs], ep.num_ticks, self.capacity)
                           for ep, evs in zip(self.episodes, kept)]
        # What retained each slot's window, for the model's event tags (ModelConfig.memory_event_tags).
        self._event_codes = [memory_schedule([ev.tick for ev in evs], ep.num_ticks, self.capacity,
                                             values=[event_code(ev.skill_index, ev.outcome) for ev in evs])
                             for ep, evs in zip(self.episodes, kept)]

    def select_events(self) -> list[list[SelectedEvent]]:
        """Run the current predictor over every training episode (annotated active skill, or the tracker's
        under ``stage2_events: tracker``, or either per episode under ``mixed``) and return the events."""
        started = time.perf_counter()
        mode = self.config.stage2_events
        if mode == "annotated":
            events = [annotated_events(self.selection_task, ep) for ep in self.episodes]
        else:
            features = [self._episode_features(e) for e in range(len(self.episodes))]
            sources = {"selected": ["oracle"], "tracker": ["tracker"], "mixed": ["oracle", "tracker"]}[mode]
            by_source = [select_events(self.model, self.selection_task, self.episodes, self.embedding_table,
                                       self.capacity, features=features, active_source=source)
                         for source in sources]
            if len(by_source) == 1:
                events = by_source[0]
            else:  # each episode's memory from one of the two, drawn per refresh (a resumed run draws the same)
                rng = np.random.default_rng([self.config.seed, self.global_step, 0x313D])
                events = [pair[int(rng.integers(2))] for pair in zip(*by_source)]
        if self.context.distributed:
            # Rank 0's selection on every rank: flatten to (episode, tick, skill, outcome, progress * 1e9).
            flat: list[int] = []
            for e, episode_events in enumerate(events):
                for ev in episode_events:
                    flat += [e, ev.tick, ev.skill_index, ev.outcome, int(round(ev.progress * 1e9))]
            flat = self.context.broadcast_ints(flat)
            events = [[] for _ in self.episodes]
            for i in range(0, len(flat), 5):
                e, tick, skill, outcome, progress = flat[i : i + 5]
                events[e].append(SelectedEvent(tick, skill, outcome, progress / 1e9))
        lead = self.config.event_max_lead if mode != "annotated" else None  # annotated events are never early
        early = ""
        self.events_replaced = 0
        if lead is not None:
            corrected = [replace_early_events(self.selection_task, ep, evs, lead)
                         for ep, evs in zip(self.episodes, events)]
            events = [evs for evs, _ in corrected]
            self.events_replaced = sum(n for _, n in corrected)
            early = f"; {self.events_replaced} fired more than {lead} ticks early, replaced by the annotated event"
        total = sum(len(x) for x in events)
        annotated = sum(len(ep.meta["annotation"]["skills"]) for ep in self.episodes)
        self._log(f"event selection ({self.config.stage2_events}): {total} events in {len(self.episodes)} episodes "
                  f"({annotated} annotated skill instances) in {time.perf_counter() - started:.1f} s{early}")
        return events

    def on_epoch_start(self, epoch: int) -> None:
        if self.config.encoder_epochs and epoch >= self.config.encoder_epochs:
            self.freeze_encoders()
        if self.selection_due(epoch) and self.events_epoch != epoch:
            self._set_events(self.select_events(), epoch)
            if self.context.is_main:
                self.run.create()
                atomic_write_text(self.run.events_path, json.dumps(self._events_json(), indent=1))
                self._log_record({"step": self.global_step, "epoch": epoch,
                                  "events": sum(len(x) for x in self.events or []),
                                  "events_replaced": self.events_replaced})
        if self.hard_negatives_due(epoch) and self.hard_negatives_epoch != epoch:
            self._set_hard_negatives(self.find_hard_negatives(), epoch)
            self._log_record({"step": self.global_step, "epoch": epoch,
                              "hard_negatives": int(sum(len(x) for x in self.hard_negatives or []))})

    # ------------------------------------------------------------------------------ hard negatives
    def hard_negatives_due(self, epoch: int) -> bool:
        """With ``hard_negative_weight`` set: every R epochs from R epochs into stage 2 (after the events,
        so with the memories the epoch trains with), with or without a memory. Not at stage 2's start:
        the model there has not been trained with its memories yet, and a fresh or RGB-stage head is at
        or beyond the level on most ticks (lamp: 18.6k of the 24.9k candidates), which would turn the
        first R epochs into training on those ticks alone."""
        first = self.config.stage1_epochs
        every = self.config.event_refresh_every
        return self.config.hard_negative_weight != 1.0 and epoch >= first + every and (epoch - first) % every == 0

    def find_hard_negatives(self, chunk: int = 512) -> list[np.ndarray]:
        """Per episode, the ticks (sorted int64) whose annotated active skill is discrete or conditional,
        whose target for it is 0, and where the current model, fed exactly as a training step feeds it
        (same windows, same memory schedule), predicts ``|progress| >= hard_negative_level`` for it."""
        started = time.perf_counter()
        terminal = np.array([s.progress_type in (ProgressType.DISCRETE, ProgressType.CONDITIONAL)
                             for s in self.task.skills])
        level = self.config.hard_negative_level
        was_training = self.model.training
        self.model.eval()
        out: list[np.ndarray] = []
        candidates = 0
        try:
            with torch.no_grad():
                for e, ep in enumerate(self.episodes):
                    active = np.asarray(ep.active, dtype=np.int64)
                    targets = np.asarray(ep.targets)
                    valid = active >= 0
                    ticks = np.flatnonzero(valid & terminal[np.where(valid, active, 0)])
                    ticks = ticks[targets[ticks, active[ticks]] == 0]
                    candidates += ticks.size
                    hard = []
                    for lo in range(0, ticks.size, chunk):
                        part = ticks[lo:lo + chunk]
                        skills = active[part]
                        samples = TickSamples(np.full(part.size, e, np.int64), part, skills, np.ones(part.size, bool))
                        batch = self.batcher.build(samples, self._schedules, self._event_codes)
                        predicted = self.forward_module(batch, self.embedding_table[batch.skill]).float().cpu().numpy()
                        hard.append(part[np.abs(predicted) >= level])
                    out.append(np.concatenate(hard) if hard else np.zeros(0, np.int64))
        finally:
            self.model.train(was_training)
        found = sum(x.size for x in out)
        self._log(f"hard negatives: {found} of {candidates} zero-target ticks of discrete / conditional skills at "
                  f"|p| >= {level:g} in {time.perf_counter() - started:.1f} s")
        return out

    def _set_hard_negatives(self, ticks: list[np.ndarray], epoch: int) -> None:
        """Use ``ticks[e]`` as episode e's hard negatives from now on: rebuild the sampler's weights."""
        self.hard_negatives = [np.asarray(t, dtype=np.int64) for t in ticks]
        self.hard_negatives_epoch = epoch
        weights = []
        for e, ep in enumerate(self.episodes):
            w = np.ones(ep.num_ticks) if self._base_weights is None else np.array(self._base_weights[e], copy=True)
            w[self.hard_negatives[e]] *= self.config.hard_negative_weight
            weights.append(w)
        self.sampler = self._tick_sampler(weights)

    def _tick_sampler(self, weights: list[np.ndarray] | None) -> TickSampler:
        """The sampler of the training ticks with per-episode tick ``weights`` (None: uniform)."""
        return TickSampler([np.asarray(ep.active) for ep in self.episodes], self.task.num_skills,
                           self.config.alpha, weights=weights)

    def _events_json(self) -> dict[str, Any]:
        return {
            "epoch": self.events_epoch,
            "episodes": {
                ep.episode: [ev.to_dict() for ev in evs] for ep, evs in zip(self.episodes, self.events or [])
            },
        }

    def extra_state(self) -> dict[str, Any]:
        hard = None if self.hard_negatives is None else {
            "epoch": self.hard_negatives_epoch,
            "episodes": {ep.episode: [int(t) for t in ticks] for ep, ticks in zip(self.episodes, self.hard_negatives)},
        }
        return {"events": self._events_json() if self.events is not None else None, "hard_negatives": hard}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        saved = state.get("events")
        if saved is None:
            self.events, self.events_epoch = None, -1
            self._schedules = self._empty_schedules()
            self._event_codes = self._empty_schedules()
            self._load_hard_negatives(state.get("hard_negatives"))
            return
        by_id = saved["episodes"]
        missing = [ep.episode for ep in self.episodes if ep.episode not in by_id]
        if missing:
            raise CheckpointError(f"checkpointed events do not cover the training episodes {missing[:5]}")
        events = [[SelectedEvent.from_dict(d) for d in by_id[ep.episode]] for ep in self.episodes]
        self._set_events(events, int(saved["epoch"]))
        self._load_hard_negatives(state.get("hard_negatives"))

    def _load_hard_negatives(self, saved: dict[str, Any] | None) -> None:
        if saved is None:
            return
        by_id = saved["episodes"]
        missing = [ep.episode for ep in self.episodes if ep.episode not in by_id]
        if missing:
            raise CheckpointError(f"checkpointed hard negatives do not cover the training episodes {missing[:5]}")
        self._set_hard_negatives([np.asarray(by_id[ep.episode], dtype=np.int64) for ep in self.episodes],
                                 int(saved["epoch"]))

    # ------------------------------------------------------------------------------ steps
    def epoch_samples(self, epoch: int) -> TickSamples:
        samples = self.sampler.sample(self.config.samples_per_epoch, epoch_rng(self.config.seed, epoch))
        if self.config.queries_per_tick > 1:
            samples = self.sampler.with_queries(samples, self.config.queries_per_tick,
                                                epoch_rng(self.config.seed, epoch, stream=1))
        return samples.take(shard_indices(len(samples), self.context.rank, self.context.world_size))

    def loss(self, samples: TickSamples) -> Tensor:
        if samples.queries is not None:
            batch = self.batcher.build(samples, self._schedules, self._event_codes)
            assert batch.queries is not None and batch.query_targets is not None and batch.query_weights is not None
            predicted = self.forward_module(batch, self.embedding_table[batch.queries])  # (B, q)
            errors = (predicted.float() - batch.query_targets) ** 2
            return (errors * batch.query_weights).sum(dim=1).mean()
        batch = self.batcher.build(samples, self._schedules, self._event_codes)
        predicted = self.forward_module(batch, self.embedding_table[batch.skill])  # (B,)
        return torch.nn.functional.mse_loss(predicted, batch.target)

    def overall_metrics(self, episodes: Sequence[EpisodeData]) -> dict[str, Any]:
        """Causal online evaluation (tracker mode, as deployed)."""
        from ..evaluation.run import evaluate

        report = evaluate(self.model, episodes, self.task, skill_embeddings=self.embedding_table,
                          device=str(self.device), memory_capacity=self.capacity)
        return report.aggregate.overall

    def checkpoint_metadata(self) -> dict[str, Any]:
        return {"memory_capacity": self.capacity}


def train(config: TrainConfig, resume: bool = False, max_steps: int | None = None, **kwargs: Any) -> TrainResult:
    """Train the model ``config`` describes (SkillFormer family or ReWiND) and return what happened."""
    if config.model_kind == "rewind":
        from .rewind_trainer import RewindTrainer

        trainer: TrainerBase = RewindTrainer(config, **kwargs)
    else:
        trainer = SkillFormerTrainer(config, **kwargs)
    try:
        return trainer.fit(resume=resume, max_steps=max_steps)
    finally:
        trainer.context.shutdown()
