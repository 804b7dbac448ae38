"""Training the ReWiND baseline with the same command, and running it causally on an episode.

ReWiND (paper, appendix "ReWiND training") is a task-progress model over frozen frame features. As
the paper scores it on skills, it is trained with *per-skill clips*: the instruction is the skill's
text embedding and the per-frame targets are that skill's progress targets (clipped to [0, 1], the
range of its sigmoid head).

- **Features.** The frozen image encoder runs once per frame of every episode; the ``(T, F)`` float32
  features are cached under ``<out>/features/rgb/`` (:mod:`.feature_cache`: a fingerprinted sidecar, so
  a changed encoder or export is never served stale features) and reused by resumed runs.
- **Clips.** A sample is a skill instance of a training episode (uniform over instances) and an end
  tick drawn uniformly over its annotated interval and as long again after it (a finished skill's
  target stays at its outcome, and evaluation queries every skill at every tick); the clip is the
  last ``clip_frames`` frames up to that tick, ``frame_stride`` ticks apart (not before the episode
  start) -- exactly the context :func:`~skillformer_core.evaluation.rewind_predict.rewind_predict_episode`
  gives the model at evaluation.
- **Augmentation.** With ``mismatch_prob`` the clip is a negative: the instruction of another skill
  whose target is zero on the whole clip (not started, not executed or failed), with zero targets --
  ReWiND's mismatched-instruction negatives, restricted to pairs where zero is the truth, so they
  never contradict the same frames queried with that skill in another clip (when no such skill
  exists the clip stays matched). Otherwise, with ``rewind_prob``, a reversed segment is appended
  (:func:`~skillformer_core.model.rewind.rewind_augment`: progress decreases along it).
- **Schedule.** ReWiND's "1e-4 decaying to 1e-5 after 500 warm-up steps" is ``lr: 1e-4, schedule:
  cosine, min_lr_ratio: 0.1, warmup_steps: 500`` (the CPU configs scale the warm-up to their budget).

Every epoch's clips (indices, instruction, augmentation) are drawn up front from ``(seed, epoch)``, so
resuming mid-epoch replays exactly the same clips.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import torch
from torch import Tensor, nn

from ..errors import ConfigError, DatasetError
from .config import TrainConfig
from ..evaluation.rewind_predict import causal_clip, episode_features, rewind_predict_episode
from .sampler import epoch_rng, shard_indices
from .base_trainer import TrainerBase

__all__ = ["ClipSamples", "RewindTrainer"]


@dataclass(frozen=True)
class ClipSamples:
    """One epoch's clips: per clip the episode, the frame indices, targets and instruction (skill)."""

    episode: np.ndarray  # (N,) int64
    frames: list[np.ndarray]  # N arrays (L_i,) int64 frame indices (after augmentation)
    targets: list[np.ndarray]  # N arrays (L_i,) float32 in [0, 1]
    instruction: np.ndarray  # (N,) int64 skill index of the instruction
    skill: np.ndarray  # (N,) int64 skill whose instance the clip shows (== instruction unless mismatched)
    kind: tuple[str, ...]  # "plain" | "rewound" | "mismatched"

    def __len__(self) -> int:
        return int(self.episode.shape[0])

    def take(self, index: np.ndarray | slice) -> "ClipSamples":
        rows = np.arange(len(self))[index]
        return ClipSamples(self.episode[rows], [self.frames[i] for i in rows], [self.targets[i] for i in rows],
                           self.instruction[rows], self.skill[rows], tuple(self.kind[i] for i in rows))


class RewindTrainer(TrainerBase):
    """ReWiND on per-skill clips of frozen features (``model.kind: rewind``)."""

    trainer_kind = "rewind"

    def __init__(self, config: TrainConfig, **kwargs: Any) -> None:
        if config.model_kind != "rewind":
            raise ConfigError(f"RewindTrainer needs model.kind 'rewind', got {config.model_kind!r}")
        if config.rewind.clip_frames > config.model.max_frames:
            raise ConfigError(f"rewind.clip_frames={config.rewind.clip_frames} exceeds the model's "
                              f"max_frames={config.model.max_frames}")
        if config.queries_per_tick != 1:
            raise ConfigError(f"queries_per_tick={config.queries_per_tick} is for SkillFormer models: ReWiND is "
                              "queried with the task-level instruction (and mismatched ones); set it to 1")
        super().__init__(config, **kwargs)
        if self.task.num_skills < 2 and config.rewind.mismatch_prob > 0:
            raise ConfigError(f"task {self.task.name!r} has one skill: mismatched negatives need two")
        self.targets = [np.clip(np.asarray(ep.targets, dtype=np.float32), 0.0, 1.0) for ep in self.episodes]
        # Skill instances of every episode as (episode, skill, first tick, last tick).
        instances = []
        for e, ep in enumerate(self.episodes):
            active = np.asarray(ep.active)
            for skill in range(self.task.num_skills):
                ticks = np.flatnonzero(active == skill)
                if ticks.size:
                    instances.append((e, skill, int(ticks[0]), int(ticks[-1])))
        if not instances:
            raise DatasetError(f"{config.data}: no annotated skill instance in the training episodes")
        self.instances = np.asarray(instances, dtype=np.int64)  # (I, 4)
        self.features = self._load_features()  # (sum T, F) on the device
        lengths = [ep.num_ticks for ep in self.episodes]
        self.offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)

    def build_model(self) -> nn.Module:
        from ..model.rewind import ReWiNDModel

        return ReWiNDModel(self.config.model)

    def _load_features(self) -> Tensor:
        from .feature_cache import FrozenFeatures

        started = time.perf_counter()
        # Frames go in as stored: the encoder resizes them itself, exactly as episode_features (and so
        # rewind_predict_episode) feeds them.
        build = lambda write: FrozenFeatures.build(  # noqa: E731
            self.model.image_encoder, self.model.config.image_encoder.to_dict(), self.episodes, ("rgb",), None,
            self.run.features_dir / "rgb", self.device, write=write, batch_frames=self.config.rewind.feature_batch)
        frozen = build(self.context.is_main)
        self.context.barrier()
        if not self.context.is_main:
            frozen = build(False)  # rank 0 wrote the cache; read it
        self._log(f"frame features of {len(self.episodes)} episodes ready in {time.perf_counter() - started:.1f} s")
        return frozen.table  # rows: episode after episode (one stream), as self.offsets assumes

    def epoch_samples(self, epoch: int) -> ClipSamples:
        from ..model.rewind import rewind_augment

        cfg = self.config.rewind
        rng = epoch_rng(self.config.seed, epoch)
        n = self.config.samples_per_epoch
        picks = rng.integers(0, len(self.instances), size=n)
        episodes, frames, targets, instructions, skills, kinds = [], [], [], [], [], []
        for row in self.instances[picks]:
            e, skill, first, last = (int(v) for v in row)
            # The skill's interval and as long again after it (capped at the episode end), where its
            # target stays at the outcome: evaluation queries every skill at every tick, and a model
            # that never saw a finished skill would not know that it stays finished.
            horizon = min(self.episodes[e].num_ticks - 1, last + (last - first + 1))
            end = int(rng.integers(first, horizon + 1))
            index = causal_clip(end, cfg.clip_frames, cfg.frame_stride)
            values = self.targets[e][index, skill]
            instruction, kind = skill, "plain"
            if rng.random() < cfg.mismatch_prob:
                # A negative is a skill whose (clipped) target is zero on every frame of the clip: not
                # started yet, not executed in this episode, or failed. Its zero target is then the truth,
                # not a contradiction of the same frames queried with that skill elsewhere.
                zero = np.flatnonzero(~self.targets[e][index].any(axis=0))  # (n_zero,) skills
                zero = zero[zero != skill]
                if zero.size:
                    instruction, values, kind = int(rng.choice(zero)), np.zeros_like(values), "mismatched"
            if kind == "plain" and rng.random() < cfg.rewind_prob:
                index, values = rewind_augment(index, values, rng, max_frames=cfg.clip_frames)
                kind = "rewound"
            episodes.append(e)
            frames.append(np.asarray(index, dtype=np.int64))
            targets.append(np.asarray(values, dtype=np.float32))
            instructions.append(instruction)
            skills.append(skill)
            kinds.append(kind)
        samples = ClipSamples(np.asarray(episodes, dtype=np.int64), frames, targets,
                              np.asarray(instructions, dtype=np.int64), np.asarray(skills, dtype=np.int64),
                              tuple(kinds))
        return samples.take(shard_indices(n, self.context.rank, self.context.world_size))

    def loss(self, clips: ClipSamples) -> Tensor:
        batch = len(clips)
        width = max(len(f) for f in clips.frames)
        index = np.zeros((batch, width), dtype=np.int64)
        target = np.zeros((batch, width), dtype=np.float32)
        lengths = np.zeros(batch, dtype=np.int64)
        for b, (e, frames, values) in enumerate(zip(clips.episode, clips.frames, clips.targets)):
            index[b, : len(frames)] = self.offsets[e] + frames
            target[b, : len(frames)] = values
            lengths[b] = len(frames)
        feats = self.features[torch.from_numpy(index).to(self.device)]  # (B, L, F)
        text = self.embedding_table[torch.from_numpy(clips.instruction).to(self.device)]  # (B, E)
        lengths_t = torch.from_numpy(lengths).to(self.device)
        predicted = self.forward_module(feats, text, lengths_t)  # (B, L), 0 past each length
        valid = (torch.arange(width, device=self.device)[None, :] < lengths_t[:, None]).float()  # (B, L)
        error = (predicted - torch.from_numpy(target).to(self.device)) ** 2 * valid
        return error.sum() / valid.sum()

    def overall_metrics(self, episodes: Sequence[Any]) -> dict[str, Any]:
        """Per-skill metrics of :func:`rewind_predict_episode`, pooled over all (episode, skill) pairs."""
        from ..evaluation.metrics import aggregate, episode_metrics

        per_episode = []
        for ep in episodes:
            progress = rewind_predict_episode(self.model, ep, self.task, self.embedding_table,
                                              frame_stride=self.config.rewind.frame_stride,
                                              clip_frames=self.config.rewind.clip_frames)
            per_episode.append(episode_metrics(progress, np.asarray(ep.targets), self.task.skill_names,
                                               tick_stamps_ns=np.asarray(ep.tick_stamps_ns)))
        return aggregate(per_episode, self.task.skill_names).overall

    def checkpoint_metadata(self) -> dict[str, Any]:
        return {"rewind": {"clip_frames": self.config.rewind.clip_frames,
                           "frame_stride": self.config.rewind.frame_stride}}
