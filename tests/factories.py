"""Small, real objects for tests: a tiny randomly initialised SkillFormer checkpoint for every task, and
a tiny export root of random-image episodes.

The weights are random (seeded), so outputs are meaningful only as numbers to compare, never as
progress estimates; tests use them to exercise loading, the runtime and the nodes end to end.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from skillformer_core.annotations import EpisodeAnnotation, SkillInstance, active_skill_indices, progress_targets
from skillformer_core.dataset import write_episode, write_index
from skillformer_core.model import (
    EncoderConfig,
    ModelConfig,
    SkillEmbeddings,
    build_model,
    save_checkpoint,
)
from skillformer_core.tasks import builtin_task, builtin_task_names


def tiny_model_config(**overrides) -> ModelConfig:
    encoder = dict(kind="conv", image_size=(64, 48), channels=(8, 16), norm_groups=4)
    fields = dict(
        d_model=32, n_heads=2, n_layers=1, ff_mult=2, dropout=0.0, memory_slots=3, text_dim=384,
        rgb_encoder=EncoderConfig(**encoder), tactile_encoder=EncoderConfig(**encoder),
    )
    fields.update(overrides)
    return ModelConfig(**fields)


def tiny_checkpoint(path: Path, seed: int = 0, **overrides) -> Path:
    """Save a tiny random model with random skill embeddings for all builtin tasks at ``path``."""
    torch.manual_seed(seed)
    config = tiny_model_config(**overrides)
    model = build_model(config)
    gen = torch.Generator().manual_seed(seed + 1)
    embeddings = []
    for name in builtin_task_names():
        task = builtin_task(name)
        emb = torch.randn(task.num_skills, config.text_dim, generator=gen)
        embeddings.append(SkillEmbeddings(task=name, skill_names=task.skill_names,
                                          embeddings=emb / emb.norm(dim=1, keepdim=True)))
    save_checkpoint(path, model, skill_embeddings=embeddings, metadata={"purpose": "tests"})
    return path


def tiny_export(root: Path, task_name: str = "lamp_replacement", episodes: int = 2, ticks: int = 24,
                seed: int = 0) -> Path:
    """An export root of ``episodes`` random-image 64x48 episodes at 25 Hz, every skill executed once in
    order over equal spans, all in the test split (``open_dataset(root, "test")``)."""
    task = builtin_task(task_name)
    rng = np.random.default_rng(seed)
    start_ns = 1_700_000_000_000_000_000
    metas = []
    for e in range(episodes):
        episode = f"{task.name.split('_')[0]}_{e}"
        stamps = start_ns + np.arange(ticks, dtype=np.int64)[:, None] * 40_000_000 + np.array([0, 1, 2]) * 1_000_000
        tick_stamps = stamps.max(axis=1)  # (T,) newest member
        edges = np.linspace(0, ticks - 1, task.num_skills + 1).astype(int)
        skills = tuple(SkillInstance(s.name, s.progress_type, int(tick_stamps[edges[i] + (1 if i else 0)]),
                                     int(tick_stamps[edges[i + 1]])) for i, s in enumerate(task.skills))
        annotation = EpisodeAnnotation(task.name, episode, skills)
        meta = {"task": task.name, "episode": episode, "source_bag": "x", "skill_names": list(task.skill_names),
                "num_ticks": ticks, "tick_rate_hz": 25.0, "rgb_size": [64, 48], "tactile_size": [64, 48],
                "ramp_frames": 5, "annotation": annotation.to_dict(), "sync": {}}
        arrays = {name: rng.integers(0, 256, (ticks, 48, 64, 3), dtype=np.uint8)
                  for name in ("rgb", "tactile_left", "tactile_right")}
        arrays.update(stamps_ns=stamps, tick_stamps_ns=tick_stamps,
                      targets=progress_targets(annotation, task, tick_stamps),
                      active=active_skill_indices(annotation, task, tick_stamps))
        write_episode(root, meta, arrays)
        metas.append({"format": "skillformer.episode", "version": 1, **meta})
    write_index(root, metas, test_fraction=1.0)
    return root
