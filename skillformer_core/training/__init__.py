"""Training: configs, tick sampling, event selection, the trainers and resumable checkpoints.

Files: ``config.py`` (TrainConfig from YAML with ``base:`` inheritance), ``sampler.py`` (which ticks and
skill queries an epoch visits), ``train_data.py`` (the training episodes' checks and recomputed targets),
``frames.py`` (memmap -> encoder input, as online), ``events.py`` (stage-2 event selection, equal to the
online estimator in oracle mode), ``batches.py`` (ticks -> window tokens), ``feature_cache.py`` (frozen
encoders' features, computed once), ``optimization.py`` (learning-rate schedule, AdamW groups, precision),
``base_trainer.py`` (the loop every trainer shares), ``trainer.py`` (the SkillFormer trainer and
``train``), ``rewind_trainer.py`` (the ReWiND baseline and its causal prediction), ``optim_state.py`` /
``run_dir.py`` (pickle-free optimizer/RNG state and atomic checkpoints), ``distributed.py`` (torchrun
ranks).
"""

from __future__ import annotations

from .config import EvalConfig, RewindTrainConfig, TrainConfig, load_train_config, train_config_from_dict
from ..estimator.batched import SelectedEvent, select_episode_events
from .events import select_events
from .sampler import TickSampler, TickSamples, epoch_rng, shard_indices
from .rewind_trainer import RewindTrainer
from .base_trainer import TrainResult
from .optimization import lr_factor
from .trainer import SkillFormerTrainer, train

__all__ = [
    "TrainConfig",
    "EvalConfig",
    "RewindTrainConfig",
    "load_train_config",
    "train_config_from_dict",
    "TickSampler",
    "TickSamples",
    "epoch_rng",
    "shard_indices",
    "SelectedEvent",
    "select_episode_events",
    "select_events",
    "SkillFormerTrainer",
    "RewindTrainer",
    "TrainResult",
    "lr_factor",
    "train",
]
