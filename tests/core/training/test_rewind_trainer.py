"""The ReWiND baseline's training (clips, augmentations, feature cache, resume) and causal prediction."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from skillformer_core.model.checkpoint import load_checkpoint
from skillformer_core.training.config import train_config_from_dict
from skillformer_core.evaluation.rewind_predict import causal_clip, rewind_predict_episode
from skillformer_core.training.rewind_trainer import RewindTrainer

from .conftest import SIZE, tiny_train_dict


def rewind_model_dict() -> dict:
    # A frozen random conv stands in for EfficientNet-Lite0: same code path, milliseconds per frame.
    return {"kind": "rewind", "d_model": 16, "n_heads": 2, "n_layers": 1, "ff_mult": 2, "dropout": 0.1,
            "max_frames": 8,
            "image_encoder": {"kind": "conv", "image_size": list(SIZE), "channels": [8, 8], "norm_groups": 4,
                              "freeze": True}}


def _trainer(data: Path, out: Path, embeddings, **changes) -> RewindTrainer:
    values = dict(model=rewind_model_dict(), stage1_epochs=3, stage2_epochs=0, samples_per_epoch=32,
                  schedule="cosine", warmup_steps=2, min_lr_ratio=0.1,
                  rewind={"clip_frames": 8, "frame_stride": 2})
    values.update(changes)
    config = train_config_from_dict(tiny_train_dict(data, out, **values))
    return RewindTrainer(config, skill_embeddings=embeddings, log=lambda _m: None)


def test_causal_clip_windows() -> None:
    assert causal_clip(0, 16, 4).tolist() == [0]
    assert causal_clip(9, 4, 4).tolist() == [1, 5, 9]
    assert causal_clip(30, 4, 4).tolist() == [18, 22, 26, 30]


def test_augmentations_rewind_and_negatives(lamp_export: Path, lamp_embeddings, tmp_path: Path) -> None:
    trainer = _trainer(lamp_export, tmp_path / "run", lamp_embeddings, samples_per_epoch=600)
    clips = trainer.epoch_samples(0)
    kinds = np.array(clips.kind)
    mismatched = (kinds == "mismatched").mean()
    # 20% are drawn as negatives; those near an episode's end, where every skill has started, stay matched.
    assert 0.08 < mismatched <= 0.2 + 0.04
    assert abs((kinds == "rewound").mean() - 0.8 * (1 - mismatched)) < 0.06
    for i in np.flatnonzero(kinds == "mismatched"):
        assert clips.instruction[i] != clips.skill[i]
        assert not clips.targets[i].any()  # negatives: zero progress everywhere ...
        frames = clips.frames[i]  # ... which is the instruction's true (clipped) target on those frames
        assert not trainer.targets[clips.episode[i]][frames, clips.instruction[i]].any()
    # Clips also cover the time after a skill ended, where its target stays 1: a target reaches 1 at the
    # skill's last tick, so two trailing 1s mean the clip ends after the skill did.
    after = [i for i in np.flatnonzero(kinds == "plain") if len(clips.targets[i]) > 1
             and (clips.targets[i][-2:] == 1.0).all()]
    assert len(after) > 5
    decreasing = 0
    for i in np.flatnonzero(kinds == "rewound"):
        frames, targets = clips.frames[i], clips.targets[i]
        assert clips.instruction[i] == clips.skill[i] and len(frames) <= 8
        if len(frames) < 3:
            continue
        peak = int(np.argmax(frames))
        # Forward up to the turning frame, then the same frames backwards: progress never rises again.
        assert (np.diff(frames[: peak + 1]) > 0).all() and (np.diff(frames[peak:]) < 0).all()
        assert (np.diff(targets[peak:]) <= 0).all()
        decreasing += int(targets[-1] < targets[peak])
    assert decreasing > 10  # rewinding a continuous skill really lowers its target
    for i in np.flatnonzero(kinds == "plain"):
        assert (np.diff(clips.targets[i]) >= 0).all()  # an unaugmented clip of a skill never regresses
    assert all(((t >= 0) & (t <= 1)).all() for t in clips.targets)


def test_training_caches_features_and_resumes_identically(lamp_export: Path, lamp_embeddings,
                                                          tmp_path: Path) -> None:
    full = _trainer(lamp_export, tmp_path / "full", lamp_embeddings)
    result = full.fit()
    assert result.finished and result.global_step == 12 and np.isfinite(result.last_loss)
    cached = sorted(p.name for p in (tmp_path / "full" / "features" / "rgb").glob("*.npy"))
    assert cached == sorted(f"{ep.episode}__rgb.npy" for ep in full.episodes)
    first = _trainer(lamp_export, tmp_path / "split", lamp_embeddings)
    first.fit(max_steps=5)
    stamp = (tmp_path / "split" / "features" / "rgb" / cached[0]).stat().st_mtime_ns
    second = _trainer(lamp_export, tmp_path / "split", lamp_embeddings)
    assert (tmp_path / "split" / "features" / "rgb" / cached[0]).stat().st_mtime_ns == stamp  # reused, not recomputed
    second.fit(resume=True)
    for key, value in full.model.state_dict().items():
        assert torch.equal(value, second.model.state_dict()[key]), key
    loaded = load_checkpoint(tmp_path / "split" / "model")
    assert loaded.model_type == "rewind"
    assert loaded.metadata["rewind"] == {"clip_frames": 8, "frame_stride": 2}


def test_loss_decreases(lamp_export: Path, lamp_embeddings, tmp_path: Path) -> None:
    trainer = _trainer(lamp_export, tmp_path / "run", lamp_embeddings, stage1_epochs=12, samples_per_epoch=64,
                       lr=3e-3, log_every=1, schedule="constant", warmup_steps=0)
    trainer.fit()
    lines = (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()
    losses = [json.loads(x)["loss"] for x in lines if "loss" in json.loads(x)]
    assert len(losses) == 96  # 12 epochs x 64 clips / batch 8
    assert np.mean(losses[-16:]) < 0.75 * np.mean(losses[:16])


def test_predict_episode_is_causal(lamp_export: Path, lamp_embeddings, lamp, tmp_path: Path) -> None:
    trainer = _trainer(lamp_export, tmp_path / "run", lamp_embeddings)
    episode = trainer.episodes[0]
    model = trainer.model
    table = lamp_embeddings.embeddings
    progress = rewind_predict_episode(model, episode, lamp, table, frame_stride=2, clip_frames=8)
    assert progress.shape == (episode.num_ticks, lamp.num_skills) and progress.dtype == np.float32
    assert ((progress > 0) & (progress < 1)).all()
    assert model.training  # restored
    features = trainer.features[: episode.num_ticks].clone()
    again = rewind_predict_episode(model, episode, lamp, table, frame_stride=2, clip_frames=8, features=features)
    np.testing.assert_allclose(again, progress, atol=1e-6)
    cut = 20
    features[cut + 1:] = torch.randn_like(features[cut + 1:])  # the future changes ...
    changed = rewind_predict_episode(model, episode, lamp, table, frame_stride=2, clip_frames=8, features=features)
    np.testing.assert_allclose(changed[: cut + 1], progress[: cut + 1], atol=1e-6)  # ... the past does not
    assert not np.allclose(changed[cut + 1:], progress[cut + 1:])
    # Manual check of one tick: the output at the newest frame of its causal clip.
    t, k = 17, 2
    clip = causal_clip(t, 8, 2)
    with torch.no_grad():
        model.eval()
        expected = model(trainer.features[torch.from_numpy(clip)][None], table[k][None])[0, -1].item()
    assert progress[t, k] == pytest.approx(expected, abs=1e-6)


def test_predict_episode_under_perturbations(lamp_export: Path, lamp_embeddings, lamp, tmp_path: Path) -> None:
    from skillformer_core.estimator.perturbations import parse_perturbation

    trainer = _trainer(lamp_export, tmp_path / "run", lamp_embeddings)
    episode, model, table = trainer.episodes[0], trainer.model, lamp_embeddings.embeddings
    features = trainer.features[: episode.num_ticks].clone()
    clean = rewind_predict_episode(model, episode, lamp, table, frame_stride=2, clip_frames=8)

    def run(name: str, **kw) -> np.ndarray:
        return rewind_predict_episode(model, episode, lamp, table, frame_stride=2, clip_frames=8,
                                      perturbation=parse_perturbation(name), **kw)

    # No touch and no memory in ReWiND: these leave every value as it is.
    for name in ("tactile_blackout", "memory_blackout", "event_jitter:5"):
        np.testing.assert_allclose(run(name), clean, atol=1e-6)
    # Sampling speed x2 is the clean model at twice the frame stride.
    doubled = rewind_predict_episode(model, episode, lamp, table, frame_stride=4, clip_frames=8)
    np.testing.assert_allclose(run("speed:2"), doubled, atol=1e-6)
    # Reversal: tick t's value is read at the last position of the clip presented oldest-last.
    t, k = 17, 1
    clip = causal_clip(t, 8, 2)[::-1].copy()
    with torch.no_grad():
        model.eval()
        expected = model(features[torch.from_numpy(clip)][None], table[k][None])[0, -1].item()
    assert run("reverse")[t, k] == pytest.approx(expected, abs=1e-5)
    # A frame perturbation re-encodes the perturbed wrist images (and refuses stale features).
    blurred = run("blur:7")
    assert blurred.shape == clean.shape and not np.allclose(blurred, clean)
    with pytest.raises(Exception, match="changes the frames"):
        run("blur:7", features=features)


def test_evaluation_during_training_scores_the_causal_predictor(lamp_export: Path, lamp_embeddings, lamp,
                                                                tmp_path: Path) -> None:
    from skillformer_core.recordings.dataset import open_dataset
    from skillformer_core.evaluation.metrics import aggregate, episode_metrics
    from skillformer_core.evaluation.rewind_predict import rewind_predict_episode

    trainer = _trainer(lamp_export, tmp_path / "run", lamp_embeddings,
                       eval={"every_epochs": 1, "split": "test", "max_episodes": 1})
    trainer.fit()
    records = [json.loads(line) for line in (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()]
    evals = [r for r in records if "eval_episodes" in r]
    assert [r["epoch"] for r in evals] == [0, 1, 2] and all(r["eval_episodes"] == 1 for r in evals)
    episode = open_dataset(lamp_export, "test")[0]
    progress = rewind_predict_episode(trainer.model, episode, lamp, trainer.embedding_table, frame_stride=2,
                                      clip_frames=8)
    expected = aggregate([episode_metrics(progress, np.asarray(episode.targets), lamp.skill_names,
                                          tick_stamps_ns=np.asarray(episode.tick_stamps_ns))],
                         lamp.skill_names).overall["mse"].mean
    assert evals[-1]["eval_mse"] == pytest.approx(expected, rel=1e-5)
    assert trainer.model.training
