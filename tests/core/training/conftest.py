"""Fixtures of the training tests: tiny exported datasets written in tmp_path and tiny model configs.

The synthetic episodes are learnable on purpose: the RGB frame's red level is the active skill's
progress and its green level names the active skill, the tactile frames carry a contact pattern that
grows inside discrete skills. A few dozen optimizer steps of a tiny model visibly reduce the loss.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import yaml

from skillformer_core.recordings.annotations import EpisodeAnnotation, SkillInstance, active_skill_indices, progress_targets
from skillformer_core.recordings.dataset import split_of, write_episode, write_index
from skillformer_core.model.text import SkillEmbeddings
from skillformer_core.tasks import TaskSpec, builtin_task

TICK_NS = 40_000_000  # 25 Hz
SIZE = (16, 12)  # (W, H) of every exported stream in these tests


def tiny_model_dict(**changes: Any) -> dict[str, Any]:
    """A SkillFormer small enough for a CPU step in a few milliseconds."""
    encoder = {"kind": "conv", "image_size": list(SIZE), "channels": [8, 8], "norm_groups": 4}
    model = {
        "d_model": 16, "n_heads": 2, "n_layers": 1, "ff_mult": 2, "dropout": 0.1,
        "rgb_horizon": 2, "rgb_stride": 2, "tactile_horizon": 3, "tactile_stride": 1,
        "memory_slots": 3, "rgb_encoder": encoder, "tactile_encoder": dict(encoder),
    }
    model.update(changes)
    return model


def _episode_annotation(task: TaskSpec, episode: str, num_ticks: int, rng: np.random.Generator,
                        outcome_of: dict[str, int] | None = None) -> EpisodeAnnotation:
    """Skills along the task graph from its start, splitting the ticks with 1-tick gaps."""
    order: list[str] = []
    name: str | None = task.start
    outcome_of = outcome_of or {}
    while name is not None and len(order) < 6:
        order.append(name)
        name = task.skill(name).successor(outcome_of.get(name, 1))
    cuts = np.sort(rng.choice(np.arange(4, num_ticks - 4), size=len(order) - 1, replace=False))
    bounds = np.concatenate([[0], cuts, [num_ticks - 1]])
    instances = []
    for i, skill in enumerate(order):
        start, end = int(bounds[i]) + (1 if i else 0), int(bounds[i + 1]) - 1
        end = max(end, start + 1)
        spec = task.skill(skill)
        instances.append(SkillInstance(skill, spec.progress_type, 1_000 + start * TICK_NS, 1_000 + end * TICK_NS,
                                       outcome_of.get(skill, 1)))
    return EpisodeAnnotation(task.name, episode, tuple(instances))


def write_tiny_export(root: Path, task: TaskSpec, num_train: int = 3, num_test: int = 0, num_ticks: int = 40,
                      seed: int = 0) -> Path:
    """An export root with ``num_train`` + ``num_test`` learnable episodes (ids chosen to fall in those splits)."""
    rng = np.random.default_rng(seed)
    metas = []
    wanted = {"train": num_train, "test": num_test}
    candidate = 0
    while any(wanted.values()):
        episode = f"{task.name}_{candidate:04d}"
        candidate += 1
        split = split_of(episode)
        if wanted[split] == 0:
            continue
        wanted[split] -= 1
        ann = _episode_annotation(task, episode, num_ticks, rng)
        stamps_tick = 1_000 + np.arange(num_ticks, dtype=np.int64) * TICK_NS
        stamps = np.stack([stamps_tick - 3_000_000, stamps_tick - 1_000_000, stamps_tick], axis=1)  # (T, 3)
        targets = progress_targets(ann, task, stamps_tick)
        active = active_skill_indices(ann, task, stamps_tick)
        w, h = SIZE
        noise = rng.integers(0, 12, size=(num_ticks, h, w, 3))
        rgb = np.zeros((num_ticks, h, w, 3), dtype=np.int64)
        act_progress = np.where(active >= 0, targets[np.arange(num_ticks), np.maximum(active, 0)], 0.0)
        rgb[..., 0] = (np.abs(act_progress) * 200)[:, None, None]
        rgb[..., 1] = ((active + 1) * 30)[:, None, None]
        rgb[:, : h // 2, :, 2] = 90
        rgb = np.clip(rgb + noise, 0, 255).astype(np.uint8)
        contact = np.clip(np.abs(act_progress) * 255, 0, 255)
        left = np.clip(80 + noise * 2 + contact[:, None, None, None] * (np.arange(w) < w // 2)[None, None, :, None],
                       0, 255).astype(np.uint8)
        right = np.clip(60 + noise + contact[:, None, None, None] * 0.5, 0, 255).astype(np.uint8)
        meta = {
            "task": task.name, "episode": episode, "source_bag": f"bags/{episode}",
            "skill_names": list(task.skill_names),
            "num_ticks": num_ticks, "tick_rate_hz": 25.0, "rgb_size": list(SIZE), "tactile_size": list(SIZE),
            "ramp_frames": 5, "annotation": ann.to_dict(), "sync": {},
        }
        arrays = {"rgb": rgb, "tactile_left": left, "tactile_right": right, "stamps_ns": stamps,
                  "tick_stamps_ns": stamps.max(axis=1), "targets": targets, "active": active}
        write_episode(root, meta, arrays)
        metas.append({"format": "skillformer.episode", "version": 1, **meta})
    write_index(root, metas)
    return root


def random_embeddings(task: TaskSpec, dim: int = 384, seed: int = 0) -> SkillEmbeddings:
    generator = torch.Generator().manual_seed(seed)
    table = torch.nn.functional.normalize(torch.randn(task.num_skills, dim, generator=generator), dim=-1)
    return SkillEmbeddings(task.name, task.skill_names, table)


def write_train_yaml(path: Path, data: dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="session")
def lamp() -> TaskSpec:
    return builtin_task("lamp_replacement")


@pytest.fixture(scope="session")
def lamp_export(tmp_path_factory: pytest.TempPathFactory, lamp: TaskSpec) -> Path:
    return write_tiny_export(tmp_path_factory.mktemp("lamp_export"), lamp, num_train=3, num_test=1)


@pytest.fixture(scope="session")
def lamp_embeddings(lamp: TaskSpec) -> SkillEmbeddings:
    return random_embeddings(lamp)


def tiny_train_dict(data: Path, out: Path, **changes: Any) -> dict[str, Any]:
    config: dict[str, Any] = {
        "task": "lamp_replacement", "data": str(data), "out": str(out), "model": tiny_model_dict(),
        "batch_size": 8, "stage1_epochs": 1, "stage2_epochs": 2, "samples_per_epoch": 24, "lr": 3e-3,
        "encoder_lr": 3e-3, "event_refresh_every": 1, "seed": 3, "num_threads": 1, "log_every": 2,
        "progress_bar": False,
    }
    config.update(changes)
    return config


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """Tiny models run fastest single-threaded, and the test machine is shared: spin-waiting intra-op
    threads on a busy 2-core box make each op 10-40x slower."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def eager_events_task(directory: Path) -> Path:
    """lamp_replacement with tiny event thresholds (an untrained model's events fire), as a task YAML."""
    data = builtin_task("lamp_replacement").to_dict()
    for skill in data["skills"]:
        skill["event_threshold"] = 1e-4
    path = directory / "lamp_eager_events.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path
