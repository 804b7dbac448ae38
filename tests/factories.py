"""Small, real objects for tests: a tiny randomly initialised SkillFormer checkpoint for every task, a
tiny export root of random-image episodes, and the files an evaluation leaves (for report tests).

The weights are random (seeded), so outputs are meaningful only as numbers to compare, never as
progress estimates; tests use them to exercise loading, the runtime and the nodes end to end.
"""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

import numpy as np
import torch

from skillformer_core.recordings.annotations import EpisodeAnnotation, SkillInstance, active_skill_indices, progress_targets
from skillformer_core.recordings.dataset import write_episode, write_index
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


def tiny_checkpoint(path: Path, seed: int = 0, tick_rate_hz: float | None = 25.0, **overrides) -> Path:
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
    metadata = {"purpose": "tests"} if tick_rate_hz is None else {"purpose": "tests", "tick_rate_hz": tick_rate_hz}
    save_checkpoint(path, model, skill_embeddings=embeddings, metadata=metadata)
    return path


def tiny_rewind_checkpoint(path: Path, task_name: str, seed: int = 0) -> Path:
    """Save a tiny random ReWiND baseline (frozen conv image encoder, 4-frame clips) for ``task_name``."""
    from skillformer_core.model.rewind import ReWiNDModel, RewindConfig

    torch.manual_seed(seed)
    config = RewindConfig(image_encoder=EncoderConfig(channels=(8, 16), norm_groups=4, freeze=True), d_model=32,
                          n_heads=2, n_layers=1, dropout=0.0, max_frames=4)
    task = builtin_task(task_name)
    emb = torch.nn.functional.normalize(torch.randn(task.num_skills, 384), dim=1)
    save_checkpoint(path, ReWiNDModel(config, load_pretrained=False),
                    skill_embeddings=[SkillEmbeddings(task=task.name, skill_names=task.skill_names, embeddings=emb)],
                    metadata={"rewind": {"clip_frames": 3, "frame_stride": 2}, "tick_rate_hz": 25.0})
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


def tiny_png(value: int) -> bytes:
    """A valid 2x2 grey PNG whose bytes depend on ``value`` (so images can be told apart)."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    raw = b"".join(b"\x00" + bytes([value, value]) for _ in range(2))  # filter byte + 2 pixels per row
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 2, 2, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


FAKE_SKILLS = ("reach bulb", "twist bulb")


def fake_summary(mean: float, std: float = 0.0, count: int = 3) -> dict:
    """A serialised metrics Summary."""
    return {"mean": mean, "std": std, "count": count}


def fake_eval_aggregate(mse: tuple[float, float], delay: float, r: float) -> dict:
    """A serialised Aggregate over the two FAKE_SKILLS: per-skill std 0, Overall std 2e-3 / 1 / 0.01."""
    per_skill = {s: {"mse": fake_summary(m), "delay_ticks": fake_summary(delay), "pearson_r": fake_summary(r)}
                 for s, m in zip(FAKE_SKILLS, mse)}
    return {"per_skill": per_skill,
            "overall": {"mse": fake_summary(float(np.mean(mse)), 0.002, 6),
                        "delay_ticks": fake_summary(delay, 1.0, 6), "pearson_r": fake_summary(r, 0.01, 6)}}


def fake_eval_dir(path: Path, label: str, episode: str, with_plot: bool) -> Path:
    """What ``EvalReport.write`` leaves for one 30-tick lamp episode: report.json (MSE 4e-3 / 20e-3,
    Delay 6.5, r 0.96, one event, latency 8.25 / 12.5 ms), the raw curves, and a plot (``tiny_png(10)``)
    if ``with_plot``."""
    path.mkdir(parents=True)
    ticks = 30
    progress = np.tile(np.linspace(0, 1, ticks, dtype=np.float32)[:, None], (1, 2))  # (T, 2)
    report = {"format": "skillformer.eval_report", "label": label, "task": {"name": "lamp_replacement"},
              "checkpoint": f"checkpoints/cpu_{label}", "active_source": "tracker",
              "aggregate": fake_eval_aggregate((0.004, 0.02), 6.5, 0.96), "latency": {"p50_ms": 8.25, "p99_ms": 12.5},
              "episodes": [{"episode": episode, "num_ticks": ticks,
                            "events": [{"skill_index": 0, "outcome": 1, "tick": 12}]}]}
    (path / "report.json").write_text(json.dumps(report))
    if with_plot:
        (path / "plots").mkdir()
        (path / "plots" / f"{episode}.png").write_bytes(tiny_png(10))
    (path / "predictions").mkdir()
    np.savez_compressed(path / "predictions" / f"{episode}.npz", progress=progress, targets=progress,
                        active=np.zeros(ticks, dtype=np.int64), skill_names=np.array(FAKE_SKILLS))
    return path
